"""What an infeasible request needs: every requirement whose relaxation alone makes it feasible.

When the elastic NLP (planner/planning/nlp.py) needs slack at the step limit, the request is
infeasible, and ``explain_infeasible`` names what would make it feasible, each with the value
it needs (docs/model.md, "Infeasibility"): each tolerance or bound alone, constant controls off,
and the step count, found by the deterministic search of planner/planning/step_search.py. When
not even a straight minimum step fits the drive, ``limits_conflict`` says so at once.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import shapely

from planner.model.errors import PlanInfeasible, Relaxation
from planner.model.problem import MAX_STEPS_CAP, PlanRequest
from planner.model.vehicle import RAD_S_TO_RPM, max_wheel_speed_rad_per_step
from planner.planning.candidates import SLACK_FEASIBLE, CandidateSearch, feasible, zones_entered
from planner.planning.geometry import Region, footprints
from planner.planning.nlp import SLACK_NAMES
from planner.planning.nlp_layout import NLPResult
from planner.planning.step_search import step_count_bracket


def explain_infeasible(
    search: CandidateSearch, joint: NLPResult, bisections: int
) -> PlanInfeasible:
    """Name every requirement whose relaxation alone makes the request feasible.

    Each tolerance or bound the request sets (the terminal tolerances always, the head-crossing
    rule when the head may not cross, the along-line bounds when given) is tried alone in the
    elastic NLP, the other slacks weighted 10^4 times higher, whether or not the joint elastic
    solve gave it slack: when that suffices its own smallest relaxation is reported with
    ``alone=True``. Constant controls are tried off, and the step count is searched. When no
    single requirement suffices, the joint relaxation's values are reported with ``alone=False``.
    Every solve is an elastic one of ``search.solvers_for`` (built by ``warm_up``);
    ``bisections`` is ``PlannerOptions.diagnosis_bisections``.
    """
    request, frame = search.request, search.frame
    req, n_max = request.requirements, request.limits.max_steps
    names = frame.slack_names
    alone_ok: list[Relaxation] = []
    for name in _set_slacks(search):
        others_zero = all(joint.slacks[k] < SLACK_FEASIBLE for k in names if k != name)
        if others_zero:  # the joint solve already is that requirement's relaxation alone
            if joint.slacks[name] >= SLACK_FEASIBLE:
                alone_ok.append(_relaxation(search, name, joint, True))
            continue
        weights = {k: 1.0 if k == name else 1e4 for k in names}
        alone = search.elastic(n_max, weights=weights)
        works = alone.success and all(alone.slacks[k] < SLACK_FEASIBLE for k in names if k != name)
        if works:
            alone_ok.append(_relaxation(search, name, alone, True))
    # requirements that are switches or counts: does dropping them alone make it feasible?
    if req.constant_controls:
        free = replace(frame.bounds, constant_controls=False)
        if feasible(search.elastic(n_max, free)):
            alone_ok.append(
                Relaxation(
                    "requirements.constant_controls",
                    True,
                    False,
                    "",
                    "constant_controls true: feasible with per-step controls",
                    True,
                )
            )
    infeasible_at, feasible_at = _step_count_bracket(search, bisections)
    if feasible_at is not None:
        if feasible_at - infeasible_at <= 1:
            need = f"needs {feasible_at} steps (feasible with {feasible_at}, infeasible with "
        else:
            need = (
                f"needs more than {infeasible_at} and at most {feasible_at} steps (feasible "
                f"with {feasible_at}, infeasible with "
            )
        alone_ok.append(
            Relaxation(
                "limits.max_steps",
                n_max,
                feasible_at,
                "steps",
                f"step-count limit {n_max}: {need}{infeasible_at})",
                True,
            )
        )
    zones = frame.zones
    if zones is not None and request.follow_on_steps and any(z.follow_on for z in zones.slots):
        follow = _follow_on_relaxation(request)
        if follow is not None:
            alone_ok.append(follow)
    # a plan of the request without its zones proves it feasible without the zones it enters
    zones_named = any(b.requirement.startswith("keep_out[") for b in alone_ok)
    hits = search.free_hits
    if hits and not zones_named:
        alone_ok += _zones_proven(request, hits)
    # a slack that works only jointly is not needed once one that works alone is relaxed
    blocking = alone_ok or [
        _relaxation(search, name, joint, False)
        for name in names
        if joint.slacks[name] >= SLACK_FEASIBLE
    ]
    if feasible_at is None and n_max < MAX_STEPS_CAP:
        blocking.append(
            Relaxation(
                "limits.max_steps",
                n_max,
                None,
                "steps",
                f"step-count limit {n_max}: infeasible even with {MAX_STEPS_CAP} steps",
                True,
            )
        )
    message = "no plan meets the requirements: " + "; ".join(b.message for b in blocking)
    return PlanInfeasible(message, tuple(blocking))


def _set_slacks(search: CandidateSearch) -> tuple[str, ...]:
    """The elastic slacks whose requirement the request sets (``nlp.SLACK_NAMES`` order, then
    the keep-out zones near the plan, one slack per slot)."""
    req = search.request.requirements
    along = req.final_along_min_m is not None or req.final_along_max_m is not None
    present = {
        "lateral": True,
        "heading": True,
        "head": not req.head_may_cross_centre_line,
        "along": along,
    }
    zones = search.frame.zones.slack_names if search.frame.zones is not None else ()
    return tuple(name for name in SLACK_NAMES if present[name]) + zones


def _zones_named(request: PlanRequest, indices: tuple[int, ...]) -> tuple[str, str]:
    """The request field and the names of the zones of one slot: ``keep_out[0]`` and
    ``keep_out[0] "old working"`` (merged zones joined by "and")."""
    field = " and ".join(f"keep_out[{i}]" for i in indices)
    named = " and ".join(f'keep_out[{i}] "{request.keep_out[i].name}"' for i in indices)
    return field, named


def _zones_proven(request: PlanRequest, hits: tuple[int, ...]) -> list[Relaxation]:
    """The zones a plan of the request without zones enters: feasible without them (one zone:
    alone; several: together, each entry naming the others)."""
    out = []
    for i in hits:
        others = [f"keep_out[{j}]" for j in hits if j != i]
        together = f" together with {' and '.join(others)}" if others else ""
        out.append(
            Relaxation(
                f"keep_out[{i}]",
                True,
                False,
                "",
                f'keep_out[{i}] "{request.keep_out[i].name}": no plan within the limits clears '
                f"it; feasible without it{together} (the plan without zones enters it)",
                not others,
            )
        )
    return out


def start_in_zone(request: PlanRequest) -> PlanInfeasible | None:
    """The error when the start footprint already meets a keep-out zone: every plan's swept
    region holds it, so only dropping the zone helps; None when it meets none."""
    start = footprints(np.array([request.start.as_tuple()]), request.vehicle)[0]
    return _zones_met(request, start, "the machine's start footprint already enters it")


def follow_on_blocked(request: PlanRequest, region: Region) -> PlanInfeasible | None:
    """The error when a start already on the line leaves only the follow-on steps, and their
    swept ``region`` meets keep-out zones; None when it meets none."""
    return _zones_met(
        request, region, "the start is on the line and the follow-on steps along it enter it"
    )


def _zones_met(request: PlanRequest, region: Region, how: str) -> PlanInfeasible | None:
    """``PlanInfeasible`` naming every zone ``region`` meets (``candidates.zones_entered``),
    which nothing but dropping the zone can clear; None when it meets none."""
    blocking = []
    for i in zones_entered(request, region):
        zone = request.keep_out[i]
        area = float(shapely.area(shapely.intersection(region, zone.polygon)))
        blocking.append(
            Relaxation(
                f"keep_out[{i}]",
                True,
                False,
                "",
                f'keep_out[{i}] "{zone.name}": {how} (by {area:.4f} m^2); feasible only '
                "without this zone",
                True,
            )
        )
    if not blocking:
        return None
    message = "no plan meets the requirements: " + "; ".join(b.message for b in blocking)
    return PlanInfeasible(message, tuple(blocking))


def min_step_wheel_speed(request: PlanRequest) -> float:
    """The wheel speed [rad/step] a straight minimum step needs on the more slipping track,
    ``v_min / (r (1 - i))``: above the drive's limit, no step at all is possible."""
    slip = request.slip
    return request.limits.min_step_m / (
        request.vehicle.wheel_radius_m * (1.0 - max(slip.left, slip.right))
    )


def limits_conflict(request: PlanRequest) -> PlanInfeasible:
    """The control limits themselves admit no step (the elastic NLP is infeasible)."""
    veh, lim = request.vehicle, request.limits
    need = min_step_wheel_speed(request)
    if need > max_wheel_speed_rad_per_step(veh, lim.step_duration_s):
        rpm = need / lim.step_duration_s * RAD_S_TO_RPM
        relax = Relaxation(
            "vehicle.max_wheel_speed_rpm",
            veh.max_wheel_speed_rpm,
            round(rpm * 1.001, 4),
            "rpm",
            f"a {lim.min_step_m} m step needs {rpm:.4f} rpm, above the "
            f"{veh.max_wheel_speed_rpm} rpm wheel-speed limit",
            True,
        )
    else:
        relax = Relaxation(
            "limits",
            None,
            None,
            "",
            "the step, turn, turn-change and wheel-speed limits admit no plan together",
            True,
        )
    return PlanInfeasible("no plan meets the requirements: " + relax.message, (relax,))


def _relaxation(search: CandidateSearch, name: str, res: NLPResult, alone: bool) -> Relaxation:
    """The Relaxation of one slackened requirement, from the elastic solve ``res``."""
    request = search.request
    req = request.requirements
    slack = res.slacks[name]
    how = "" if alone else " (together with the others listed)"
    zones = search.frame.zones
    if zones is not None and name in zones.slack_names:
        field, named = _zones_named(request, zones.slots[zones.slack_names.index(name)].zones)
        return Relaxation(
            field,
            True,
            False,
            "",
            f"{named}: no plan within the limits clears it (the least relaxed plan comes "
            f"{slack:.3f} m into the planner's model of the zone); feasible without it{how}",
            alone,
        )
    if name == "head":
        return Relaxation(
            "requirements.head_may_cross_centre_line",
            False,
            True,
            "",
            "head_may_cross_centre_line false: feasible when the head may cross the centre "
            f"line (it crosses by {slack:.3f} m){how}",
            alone,
        )
    if name == "lateral":
        tol = req.terminal_lateral_tol_m
        need = round(tol + slack + 5e-5, 4)  # rounded up: the reported value is feasible
        return Relaxation(
            "requirements.terminal_lateral_tol_m",
            tol,
            need,
            "m",
            f"terminal lateral tolerance {tol} m: feasible from {need:.4f} m{how}",
            alone,
        )
    if name == "heading":
        tol = math.degrees(req.terminal_heading_tol_rad)
        need = round(tol + math.degrees(slack) + 5e-4, 3)  # rounded up, as above
        return Relaxation(
            "requirements.terminal_heading_tol_deg",
            tol,
            need,
            "deg",
            f"terminal heading tolerance {tol} deg: feasible from {need:.3f} deg{how}",
            alone,
        )
    s_end = float(res.poses[-1, 0]) + float(
        request.roadway.to_road(request.start.as_tuple()[:2])[0]
    )
    field, bound = (
        ("final_along_min_m", req.final_along_min_m)
        if req.final_along_min_m is not None and s_end < req.final_along_min_m
        else ("final_along_max_m", req.final_along_max_m)
    )
    return Relaxation(
        f"requirements.{field}",
        bound,
        round(s_end, 3),
        "m",
        f"{field} {bound} m: feasible from {s_end:.3f} m{how}",
        alone,
    )


def _follow_on_relaxation(request: PlanRequest) -> Relaxation | None:
    """The most follow-on steps with which the request is feasible, when a zone blocks their
    band along the line: the elastic NLP of the request with fewer of them (none first, then
    a bisection: at most log2 of the count solves); None if even none is infeasible."""
    count = request.follow_on_steps

    def ok(k: int) -> bool:
        probe = CandidateSearch(replace(request, follow_on_steps=k))
        return feasible(probe.elastic(request.limits.max_steps))

    if not ok(0):
        return None
    lo, hi = 0, count  # feasible with lo, infeasible with hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return Relaxation(
        "follow_on_steps",
        count,
        lo,
        "steps",
        f"follow_on_steps {count}: feasible with at most {lo} follow-on steps (infeasible with "
        f"{lo + 1}): a keep-out zone lies across their way along the line",
        True,
    )


def _step_count_bracket(search: CandidateSearch, bisections: int) -> tuple[int, int | None]:
    """(largest step count proven infeasible, smallest proven feasible or None), up to
    MAX_STEPS_CAP, with the elastic NLP as the feasibility test."""
    return step_count_bracket(
        search.request.limits.max_steps, bisections, lambda n: feasible(search.elastic(n))
    )
