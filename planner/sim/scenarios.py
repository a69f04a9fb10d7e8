"""The paper's scenarios as data: the named closed-loop runs and the parameters they share.

The worked example's start, the paper's figure-6 start offset, the gains and filter settings of
the noise-free and noisy runs, and ``SCENARIOS`` (trajectories 1 and 2 without noise,
trajectory 1 with slip and UWB noise raw, filtered and against the oracle, the slip-bias
pair, and trajectory 1 round a bend; docs/tracking.md). ``scenario(name)`` gives one as a
``SimulationConfig`` for planner/sim/simulation.py to run.
"""

from __future__ import annotations

import math
from dataclasses import replace

from planner.control.config import FilterConfig
from planner.control.law import ControllerGains
from planner.model.centre_line import ArcElement, CentreLine, LineElement
from planner.model.errors import InvalidParameter
from planner.model.problem import Limits, PlanRequest, Pose, Requirements
from planner.model.roadway import Roadway
from planner.sim.plant import CLEAN, NoiseModel
from planner.sim.simulation import NOISY_BAND, SimulationConfig

WORKED_EXAMPLE = Pose(0.8, 0.0, math.radians(95.0))
PAPER_START_OFFSET = (0.2, 0.0, math.radians(2.0))
"""The paper's figure 6: the machine really starts 0.2 m and 2 deg away from the plan's start."""


CLEAN_GAINS = ControllerGains(k1=0.7, k2=0.75, eps2=0.0, k_lateral=1.5)
"""Gains for the noise-free scenarios: a stiffer lateral response (the paper, too, tuned its
gains per scenario by trial and error; ``roadheader tune`` searches them)."""

PAPER_FILTER = FilterConfig(kind="svd-ukf", slip_prior_sigma=0.01, slip_walk_std=0.0005)
"""The SVD-UKF told the paper's noise model: slip drawn every step from U[0.1, 0.35], so its
mean (0.225) is known well; the slip states only absorb a small drift."""

BIAS_FILTER = FilterConfig(kind="svd-ukf", slip_per_step_random=False, slip_walk_std=0.0)
"""The SVD-UKF for an unknown constant slip bias: a wide prior (that of U[0.1, 0.35]), no drift."""

BEND_TANGENT_POINT_M = 8.0
"""Chainage of the bend's first tangent point [m]: the worked example's start (s = 0) is 8 m
before it, so the transition ends on the arc and the residual window lies well inside it."""
BEND_RADIUS_M = 30.0
"""Radius of the bend [m]: 1.4 deg of turn per 0.72 m step, about half the turn limit."""
BEND_ANGLE_DEG = 90.0
"""How far the roadway turns [deg]: 47 m of arc, so that a run of 45 steps and the follow-on
of every plan it makes stay on the arc."""
BEND_ROADWAY = Roadway.from_centre_line(
    CentreLine(
        2.0,
        0.0,
        math.pi / 2,  # the default straight roadway's first tangent: x = 2 m, north
        (
            LineElement(BEND_TANGENT_POINT_M),
            ArcElement(BEND_RADIUS_M * math.radians(BEND_ANGLE_DEG), BEND_RADIUS_M, "right"),
            LineElement(40.0),
        ),
    )
)
"""The default roadway bending right: 8 m of tangent, a 90 deg right bend of radius 30 m
(47.1 m of arc), then 40 m of tangent."""

_TRAJ1 = PlanRequest(start=WORKED_EXAMPLE, limits=Limits(max_steps=20))
_BEND1 = replace(_TRAJ1, roadway=BEND_ROADWAY)
_TRAJ2 = PlanRequest(
    start=WORKED_EXAMPLE,
    limits=Limits(max_steps=40),
    requirements=Requirements(head_may_cross_centre_line=False),
)

SCENARIOS: dict[str, SimulationConfig] = {
    "traj1-clean": SimulationConfig(
        _TRAJ1,
        gains=CLEAN_GAINS,
        filter=FilterConfig(kind="none"),
        noise=CLEAN,
        start_offset=PAPER_START_OFFSET,
    ),
    "traj2-clean": SimulationConfig(
        _TRAJ2,
        gains=CLEAN_GAINS,
        filter=FilterConfig(kind="none"),
        noise=CLEAN,
        start_offset=PAPER_START_OFFSET,
        steps=45,
    ),
    "traj1-noisy-raw": SimulationConfig(
        _TRAJ1, filter=FilterConfig(kind="none"), noise=NoiseModel(), band=NOISY_BAND
    ),
    "traj1-noisy-svdukf": SimulationConfig(
        _TRAJ1, filter=PAPER_FILTER, noise=NoiseModel(), band=NOISY_BAND
    ),
    "traj1-noisy-oracle": SimulationConfig(
        _TRAJ1, filter=FilterConfig(kind="none"), noise=NoiseModel(), band=NOISY_BAND, oracle=True
    ),
    "slip-bias": SimulationConfig(
        _TRAJ1,
        filter=BIAS_FILTER,
        noise=NoiseModel(slip_mode="bias"),
        band=NOISY_BAND,
    ),
    "slip-bias-known": SimulationConfig(
        _TRAJ1,
        filter=BIAS_FILTER,
        noise=NoiseModel(slip_mode="bias"),
        band=NOISY_BAND,
        slip_known=True,
    ),
    "bend-clean": SimulationConfig(
        _BEND1,
        gains=CLEAN_GAINS,
        filter=FilterConfig(kind="none"),
        noise=CLEAN,
        start_offset=PAPER_START_OFFSET,
    ),
    "bend-noisy-svdukf": SimulationConfig(
        _BEND1, filter=PAPER_FILTER, noise=NoiseModel(), band=NOISY_BAND
    ),
}
"""The paper's four scenarios, the oracle floor, the slip-bias pair, and ``traj1-clean`` and
``traj1-noisy-svdukf`` on ``BEND_ROADWAY`` (docs/tracking.md, "Round a bend")."""


def scenario(name: str, seed: int = 0, **overrides: object) -> SimulationConfig:
    """A named scenario (``SCENARIOS``) as a SimulationConfig; overrides replace fields."""
    if name not in SCENARIOS:
        raise InvalidParameter("scenario", f"unknown scenario {name!r}; one of {sorted(SCENARIOS)}")
    cfg = replace(SCENARIOS[name], seed=seed)
    return replace(cfg, **overrides) if overrides else cfg  # type: ignore[arg-type]
