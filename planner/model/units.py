"""Shared conventions of every role: the float array type and angle wrapping.

Angles inside the planner are radians; headings are wrapped to (-pi, pi] wherever two of them
are compared (an estimate against a measurement, a pose against the line).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
"""A numpy array of float64 (poses, controls, covariances)."""


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Wrap angles [rad] to (-pi, pi].

    >>> round(float(wrap_angle(3 * np.pi / 2)), 6)
    -1.570796
    """
    a = np.asarray(angle, dtype=float)
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    # rounding can land just past pi on -pi: keep the range half-open, (-pi, pi]
    return np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)


def bearing_from_heading_deg(heading_deg: float) -> float:
    """The bearing [deg] of a heading [deg]: clockwise from grid north, in [0, 360).

    A heading is counter-clockwise from the mine frame's +x (east) and +y is north
    (docs/model.md), so ``bearing = 90 - heading``, wrapped to a surveyor's [0, 360).

    >>> [bearing_from_heading_deg(h) for h in (90.0, 0.0, 135.0)]
    [0.0, 90.0, 315.0]
    """
    bearing = (90.0 - heading_deg) % 360.0
    return 0.0 if bearing == 360.0 else bearing  # -1e-17 % 360 rounds up to 360


def heading_from_bearing_deg(bearing_deg: float) -> float:
    """The heading [deg] of a bearing [deg], in (-180, 180]: the inverse of
    ``bearing_from_heading_deg`` up to whole turns.

    >>> [heading_from_bearing_deg(b) for b in (0.0, 90.0, 315.0)]
    [90.0, 0.0, 135.0]
    """
    heading = (90.0 - bearing_deg) % 360.0
    return heading - 360.0 if heading > 180.0 else heading
