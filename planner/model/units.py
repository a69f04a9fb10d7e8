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
