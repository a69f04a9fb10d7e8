"""Closed-loop simulation: a plan tracked by the controller and filter against a simulated machine.

The run: plan from the request's start; the true machine starts ``start_offset`` away from it (the
paper's figure 6 has the controller remove an initial error); every step the plant's UWB pose goes
to the tracker, whose command drives the plant by the slipping tracks. Metrics follow the tracking
issue's definitions (docs/tracking.md); the paper's scenarios are planner/sim/scenarios.py.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from planner.control.config import FilterConfig, ReplanPolicy, StepPolicy, TrackerConfig
from planner.control.law import ControllerGains, pose_in_frame
from planner.control.state import TrackerOutput
from planner.control.tracking import start, step
from planner.estimation.gating import GateConfig
from planner.model.errors import InvalidParameter
from planner.model.plan import Plan
from planner.model.problem import PlanRequest
from planner.model.units import FloatArray, wrap_angle
from planner.model.vehicle import RAD_S_TO_RPM, Slip, forward_kinematics
from planner.planning.geometry import score
from planner.sim.plant import NoiseModel, Plant
from planner.sim.sweeps import RunMap, serial_map

RESIDUAL_WINDOW = 5
"""Residuals are means over the last this-many steps of a run."""

MAX_HEADING_OFFSET_RAD = math.pi / 2
"""Largest start heading offset of a run [rad]: beyond it the machine does not face the way of
its plan, which a path correction does not recover from."""


@dataclass(frozen=True)
class ConvergenceBand:
    """The band in which the 5-step moving mean of |true tracking errors| must stay."""

    lateral_m: float = 0.05
    heading_rad: float = math.radians(0.5)


CLEAN_BAND = ConvergenceBand()
NOISY_BAND = ConvergenceBand(0.15, math.radians(4.0))


@dataclass(frozen=True)
class SimulationConfig:
    """One closed-loop run."""

    request: PlanRequest
    gains: ControllerGains = field(default_factory=ControllerGains)
    filter: FilterConfig = field(default_factory=FilterConfig)
    noise: NoiseModel = field(default_factory=NoiseModel)
    replan: ReplanPolicy = field(default_factory=ReplanPolicy)
    step_policy: StepPolicy = field(default_factory=StepPolicy)
    gate: GateConfig = field(default_factory=GateConfig)
    """How the tracker checks each measurement before it is fused."""
    steps: int = 30
    """Length of the run [steps]."""
    start_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """True start minus planned start: (lateral [m] left of the start heading, along [m],
    heading [rad])."""
    band: ConvergenceBand = CLEAN_BAND
    oracle: bool = False
    """Control from the true pose and the true mean slip (the floor any estimator can reach)."""
    slip_known: bool = False
    """Tell the tracker the true mean slip (the reference run of the slip-bias scenario)."""
    seed: int = 0

    def __post_init__(self) -> None:
        # the fields are named as on the wire (POST /v1/simulations: max_steps, start_offset.*)
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise InvalidParameter("max_steps", f"must be an integer >= 1, got {self.steps!r}")
        lat, along, dth = self.start_offset
        for name, value in (("lateral_m", lat), ("along_m", along), ("heading_deg", dth)):
            if not math.isfinite(value):
                raise InvalidParameter(f"start_offset.{name}", f"must be finite, got {value}")
        if abs(dth) > MAX_HEADING_OFFSET_RAD:
            raise InvalidParameter(
                "start_offset.heading_deg",
                f"must be within +-{math.degrees(MAX_HEADING_OFFSET_RAD):g} deg, "
                f"got {math.degrees(dth):g}",
            )
        road = self.request.roadway
        planned = self.request.start.as_tuple()
        planned_s, planned_d = (float(c) for c in road.to_road(planned[:2]))
        planned_d = abs(planned_d)
        true_d = abs(float(road.to_road(true_start(self)[:2])[1]))
        if true_d > max(road.half_width_m, planned_d) + 1e-9:
            # name the component that moves the start across the corridor the most
            tangent = float(road.tangent_heading_at(planned_s))  # the line's heading there
            rel = planned[2] - tangent  # the start's heading against the line
            by_lat, by_along = abs(lat * math.cos(rel)), abs(along * math.sin(rel))
            raise InvalidParameter(
                f"start_offset.{'lateral_m' if by_lat >= by_along else 'along_m'}",
                f"puts the machine {true_d:.2f} m from the centre line, outside the "
                f"{road.width_m:g} m corridor (and farther out than the planned start, "
                f"{planned_d:.2f} m)",
            )


@dataclass(frozen=True)
class SimulationStep:
    """One simulated step."""

    k: int
    true_pose: FloatArray
    measured_pose: FloatArray
    estimate: FloatArray
    reference: FloatArray
    true_error: FloatArray
    """True pose against the reference: (along [m], lateral [m], heading [rad])."""
    output: TrackerOutput
    true_slip: Slip
    v_true_m: float
    omega_true_rad: float


@dataclass(frozen=True)
class SimulationMetrics:
    """The run's scores (true quantities, which only a simulation knows)."""

    converged_step: int | None
    residual_lateral_m: float
    residual_along_m: float
    residual_heading_deg: float
    mean_step_m: float
    rms_lateral_m: float
    wheel_speed_total_variation_rpm: float
    wheel_speed_max_change_rpm: float
    replans: int
    derived_area_m2: float
    filter_repairs: int
    slip_error: float
    """|estimated - true mean slip| at the end, worst track (0 without a filter)."""


@dataclass(frozen=True)
class SimulationResult:
    config: SimulationConfig
    plan: Plan
    steps: tuple[SimulationStep, ...]
    metrics: SimulationMetrics


def converged_step(errors: FloatArray, band: ConvergenceBand, window: int = 5) -> int | None:
    """First step (1-based) from which the moving mean of |lateral| and |heading| stays in band.

    ``errors`` has shape (n, 3) = (along, lateral, heading) per step.

    >>> e = np.zeros((10, 3)); e[:3, 1] = 1.0
    >>> converged_step(e, ConvergenceBand(0.05, 0.01), window=2)
    5
    """
    n = errors.shape[0]
    if n < window:
        return None
    kernel = np.ones(window) / window
    lat = np.convolve(np.abs(errors[:, 1]), kernel, mode="valid")
    head = np.convolve(np.abs(errors[:, 2]), kernel, mode="valid")
    inside = (lat <= band.lateral_m) & (head <= band.heading_rad)  # window ending at i+window-1
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    return first + window  # the step that completes the first window inside the band


def simulate(config: SimulationConfig, initial_plan: Plan | None = None) -> SimulationResult:
    """Run one closed loop; ``initial_plan`` (from ``initial_plan_for``) saves re-planning it
    when many seeds share a request."""
    req = config.request
    tracker_cfg = tracker_config(config)
    state, first_plan = start(tracker_cfg, initial_plan)
    plant = Plant(true_start(config), req.vehicle, config.noise, config.seed)
    if config.oracle or config.slip_known:
        tracker_cfg = replace(tracker_cfg, known_slip=plant.mean_slip)
    records: list[SimulationStep] = []
    for k in range(config.steps):
        true_pose = plant.pose.copy()
        z = true_pose.copy() if config.oracle else plant.measure()
        state, out = step(tracker_cfg, state, z)
        reference = out.reference
        cmd = out.command
        plant.step(cmd.wheel_left_rad_per_step, cmd.wheel_right_rad_per_step)
        v_t, w_t = forward_kinematics(
            cmd.wheel_left_rad_per_step, cmd.wheel_right_rad_per_step, req.vehicle, plant.last_slip
        )
        records.append(
            SimulationStep(
                k=k + 1,
                true_pose=true_pose,
                measured_pose=z,
                estimate=out.estimate,
                reference=reference,
                true_error=pose_in_frame(true_pose, reference),
                output=out,
                true_slip=plant.last_slip,
                v_true_m=float(v_t),
                omega_true_rad=float(w_t),
            )
        )
        if state.status != "executing":
            break
    return SimulationResult(
        config, first_plan, tuple(records), _metrics(config, plant, records, state.repairs)
    )


def true_start(config: SimulationConfig) -> FloatArray:
    """Where the simulated machine really starts: the planned start moved by ``start_offset``
    (x [m], y [m], heading [rad] in the mine frame)."""
    s0 = np.array(config.request.start.as_tuple())
    lat, along, dth = config.start_offset
    c, s = math.cos(s0[2]), math.sin(s0[2])
    pose: FloatArray = s0 + np.array([along * c - lat * s, along * s + lat * c, dth])
    return pose


def tracker_config(config: SimulationConfig) -> TrackerConfig:
    """The tracker configuration a simulation runs with."""
    return TrackerConfig(
        request=config.request,
        gains=config.gains,
        filter=replace(config.filter, kind="none") if config.oracle else config.filter,
        replan=config.replan,
        step_policy=config.step_policy,
        gate=config.gate,
        horizon_steps=config.steps,
    )


def initial_plan_for(config: SimulationConfig) -> Plan:
    """The plan a simulation starts from (the same for every seed)."""
    return start(tracker_config(config))[1]


def _metrics(
    config: SimulationConfig, plant: Plant, records: list[SimulationStep], repairs: int
) -> SimulationMetrics:
    req = config.request
    errors = np.array([r.true_error for r in records])
    tail = records[-RESIDUAL_WINDOW:]
    road = req.roadway
    final_poses = np.array([r.true_pose for r in tail])
    road_tail = road.pose_to_road(final_poses)
    wheels = np.array(
        [
            (r.output.command.wheel_left_rad_per_step, r.output.command.wheel_right_rad_per_step)
            for r in records
        ]
    )
    to_rpm = RAD_S_TO_RPM / req.limits.step_duration_s
    dw = np.abs(np.diff(wheels, axis=0)) * to_rpm if len(records) > 1 else np.zeros((0, 2))
    v_true = np.array([r.v_true_m for r in records])
    w_true = np.array([r.omega_true_rad for r in records])
    _, areas = score(records[0].true_pose, v_true, w_true, req.vehicle, road)
    slip_err = 0.0
    last = records[-1].output.slip
    if config.filter.kind != "none" and not (config.oracle or config.slip_known):
        mean = plant.mean_slip
        slip_err = max(abs(last.left - mean.left), abs(last.right - mean.right))
    return SimulationMetrics(
        converged_step=converged_step(errors, config.band),
        residual_lateral_m=float(np.mean(np.abs(road_tail[:, 1]))),
        residual_along_m=float(np.mean(np.abs(errors[-RESIDUAL_WINDOW:, 0]))),
        residual_heading_deg=float(np.degrees(np.mean(np.abs(wrap_angle(road_tail[:, 2]))))),
        mean_step_m=float(np.mean(v_true)),
        rms_lateral_m=float(np.sqrt(np.mean(errors[:, 1] ** 2))),
        wheel_speed_total_variation_rpm=float(dw.sum()),
        wheel_speed_max_change_rpm=float(dw.max()) if dw.size else 0.0,
        replans=sum(r.output.replanned for r in records),
        derived_area_m2=areas.derived_area_m2,
        filter_repairs=repairs,
        slip_error=slip_err,
    )


RUN_METRICS = (
    "converged_step",
    "residual_lateral_m",
    "residual_along_m",
    "residual_heading_deg",
    "mean_step_m",
    "rms_lateral_m",
    "derived_area_m2",
    "replans",
)
"""The per-run metrics of the contract (``POST /v1/simulations``, ``roadheader simulate``)."""

WORST_IS_MAX = {name: True for name in RUN_METRICS} | {"mean_step_m": False}
"""Whether the worst run of a metric is its largest (else its smallest) value."""


@dataclass(frozen=True)
class SeedRun:
    """One run of a sweep: its configuration (seed included) and the plan it starts from."""

    config: SimulationConfig
    initial_plan: Plan


def run_seed(run: SeedRun) -> SimulationResult:
    """``simulate`` of one ``SeedRun`` (the function a sweep's ``RunMap`` maps)."""
    return simulate(run.config, run.initial_plan)


def run_seeds(
    config: SimulationConfig,
    seeds: Sequence[int],
    on_result: Callable[[SimulationResult], None] | None = None,
    initial_plan: Plan | None = None,
    map_runs: RunMap = serial_map,
) -> list[SimulationResult]:
    """Run ``config`` once per seed, all from one initial plan (``initial_plan_for(config)``
    unless given), through ``map_runs`` (in order, here, by default); ``on_result`` after each
    run."""
    first = initial_plan or initial_plan_for(config)
    runs = [SeedRun(replace(config, seed=seed), first) for seed in seeds]
    return map_runs(run_seed, runs, on_result)


@dataclass(frozen=True)
class Summary:
    """Mean, standard deviation and worst value of one metric over seeds."""

    mean: float
    std: float
    worst: float
    count: int
    """Runs the statistic is over (for converged_step: the runs that converged)."""


def summarise(metrics: Sequence[SimulationMetrics]) -> dict[str, Summary]:
    """Summary of every run metric over seeds; ``converged_share`` is the converged fraction."""
    out: dict[str, Summary] = {}
    for name in (*RUN_METRICS, "wheel_speed_max_change_rpm", "filter_repairs", "slip_error"):
        raw = [getattr(m, name) for m in metrics]
        values = np.array([float(x) for x in raw if x is not None])
        if values.size == 0:
            out[name] = Summary(math.nan, math.nan, math.nan, 0)
            continue
        worst = values.max() if WORST_IS_MAX.get(name, True) else values.min()
        out[name] = Summary(float(values.mean()), float(values.std()), float(worst), values.size)
    share = float(np.mean([m.converged_step is not None for m in metrics])) if metrics else 0.0
    out["converged_share"] = Summary(share, 0.0, share, len(metrics))
    return out
