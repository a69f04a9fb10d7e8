"""POST /v1/plans and /v1/plans/compare: the contract's shapes and every input error."""

from __future__ import annotations

import math
from collections.abc import AsyncIterator
from typing import Any, get_args

import pytest

from api.client import AsyncRoadheaderClient, ProblemError
from api.problems import PROBLEM_BASE, planner_problem
from api.schemas import PlannerName
from planner.model.errors import SolverFailed
from planner.planning.search import PLANNER_NAMES
from tests.api.conftest import PLAN_BODY, WIRE_METRIC_KEYS, WORKED_START, raw, service
from tests.common import PLAN_STEP_KEYS

pytestmark = pytest.mark.anyio


@pytest.fixture(scope="module")
async def client(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[AsyncRoadheaderClient]:
    async with service(tmp_path_factory.mktemp("plans")) as c:
        yield c


def test_planner_names_match_the_planner() -> None:
    assert set(get_args(PlannerName)) == set(PLANNER_NAMES)


async def test_plan_of_the_worked_example_has_the_contract_shape(
    client: AsyncRoadheaderClient,
) -> None:
    response = await raw(client).post("/v1/plans", json=PLAN_BODY)
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/json"
    data = response.json()
    assert {"plan_id", "steps", "metrics", "swept_region", "solver"} <= set(data)
    assert set(data["steps"][0]) == PLAN_STEP_KEYS
    assert set(data["steps"][0]["wheel_speeds"]) == {
        "left_rad_s",
        "right_rad_s",
        "left_rpm",
        "right_rpm",
    }
    assert set(data["steps"][0]["pose"]) == {"x_m", "y_m", "heading_deg", "bearing_deg"}
    assert set(data["metrics"]) == WIRE_METRIC_KEYS
    assert data["swept_region"]["type"] in {"Polygon", "MultiPolygon"}
    assert {"status", "iterations", "solve_time_ms", "candidates"} <= set(data["solver"])
    assert {s["section"] for s in data["steps"]} == {"transition", "follow_on"}
    transition = [s for s in data["steps"] if s["section"] == "transition"]
    assert len(transition) == data["metrics"]["transition_steps"] <= 15
    last = transition[-1]["pose"]
    assert abs(last["x_m"] - 2.0) <= 0.01 + 1e-6  # on the line x = 2
    assert abs(last["heading_deg"] - 90.0) <= 0.2 + 1e-6
    # the same request gets the same plan id; the typed client parses the same answer
    plan = await client.plan(PLAN_BODY)
    assert plan.plan_id == data["plan_id"]
    assert plan.metrics.derived_area_m2 == pytest.approx(data["metrics"]["derived_area_m2"])


async def test_a_baseline_plans_through_the_query(client: AsyncRoadheaderClient) -> None:
    plan = await client.plan(PLAN_BODY, planner="pure_pursuit")
    assert plan.planner == "pure_pursuit"
    assert plan.metrics.transition_steps > 0


async def test_compare_returns_one_row_per_variant(client: AsyncRoadheaderClient) -> None:
    out = await client.compare(
        {
            "base": PLAN_BODY,
            "variants": [
                {"name": "optimal"},
                {"name": "arc", "planner": "arc"},
                {"name": "short steps", "limits": {"max_step_m": 0.6, "max_steps": 20}},
                {"name": "no crossing", "requirements": {"head_may_cross_centre_line": False}},
            ],
        }
    )
    names = [r.name for r in out.rows]
    assert names == ["optimal", "arc", "short steps", "no crossing"]
    optimal, arc, short, blocked = out.rows
    assert optimal.plan is not None and optimal.metrics is not None
    assert arc.plan is not None and arc.plan.planner == "arc"
    assert optimal.metrics == optimal.plan.metrics
    # the optimiser cuts no more than the engineer's arc under the same limits
    assert arc.metrics is not None
    assert optimal.metrics.derived_area_m2 <= arc.metrics.derived_area_m2 + 1e-6
    assert short.plan is not None
    assert max(s.v_m_per_step for s in short.plan.steps) <= 0.6 + 1e-6
    assert blocked.plan is None and blocked.error is not None
    assert blocked.error.type == PROBLEM_BASE + "plan-infeasible"
    assert blocked.error.blocking


@pytest.mark.parametrize(
    ("variant", "field"),
    [
        ({"name": "v", "limits": {"max_step_m": -1.0}}, "variants.1.limits.max_step_m"),
        ({"name": "v", "limits": {"max_steps": "many"}}, "variants.1.limits.max_steps"),
        ({"name": "v", "roadway": {"width_m": 2.0}}, "variants.1.roadway.width_m"),
        ({"name": "v", "planner": "magic"}, "variants.1.planner"),
        ({"name": "v", "turbo": True}, "variants.1.turbo"),
        ({"name": "optimal"}, "variants.1.name"),
    ],
)
async def test_a_bad_override_is_422_naming_the_variant_field(
    client: AsyncRoadheaderClient, variant: dict[str, Any], field: str
) -> None:
    with pytest.raises(ProblemError) as info:
        await client.compare({"base": PLAN_BODY, "variants": [{"name": "optimal"}, variant]})
    assert info.value.status == 422
    assert info.value.kind == "invalid-input"
    assert field in info.value.fields


def _with(path: str, value: Any) -> dict[str, Any]:
    """The worked-example body with one dotted field set to ``value``."""
    body: dict[str, Any] = {"start": dict(WORKED_START)}
    *parents, leaf = path.split(".")
    node = body
    for p in parents:
        node = node.setdefault(p, {})
    node[leaf] = value
    return body


@pytest.mark.parametrize(
    ("path", "value"),
    [
        ("start.x_m", math.nan),
        ("start.heading_deg", math.inf),
        ("limits.max_step_m", -math.inf),
        ("start.y_m", "0.0"),
        ("vehicle.length_m", -10.0),
        ("vehicle.width_m", 0.0),
        ("roadway.width_m", -5.0),
        ("limits.max_steps", 0),
        ("limits.max_steps", 2.5),
        ("requirements.head_may_cross_centre_line", "no"),
        ("slip.left", 1.0),
        ("follow_on_steps", -1),
        ("roadway.width_m", 2.0),  # narrower than the 2.8 m machine
        ("limits.min_step_m", 0.9),  # more than max_step_m
        ("vehicle.colour", "yellow"),
    ],
)
async def test_invalid_input_is_422_naming_the_field(
    client: AsyncRoadheaderClient, path: str, value: Any
) -> None:
    body = _with(path, value)
    # httpx refuses NaN in json=, so the body is encoded the way Python's json does it
    import json

    response = await raw(client).post(
        "/v1/plans", content=json.dumps(body), headers={"content-type": "application/json"}
    )
    assert response.status_code == 422, response.text
    assert response.headers["content-type"] == "application/problem+json"
    problem = response.json()
    assert problem["type"] == PROBLEM_BASE + "invalid-input"
    assert problem["status"] == 422
    assert problem["instance"] == "/v1/plans"
    assert path in [e["field"] for e in problem["errors"]], problem


async def test_a_solver_failure_is_a_final_422_never_a_503() -> None:
    """The planner reads no clock, so its failure is deterministic: no Retry-After. A deadline
    is the pool's 503 solver-timeout (tests/api/test_service_edge.py)."""
    exc = SolverFailed(
        "no verified plan: Maximum_Iterations_Exceeded", "Maximum_Iterations_Exceeded"
    )
    problem = planner_problem(None, exc)
    assert (problem.status, problem.type) == (422, PROBLEM_BASE + "solver-failed")
    assert problem.detail == exc.message


@pytest.mark.parametrize("planner", PLANNER_NAMES)
@pytest.mark.parametrize(
    ("path", "value"),
    [
        ("vehicle.track_gauge_m", 2.2e-313),  # subnormal: it gave a 500 with planner=arc
        ("vehicle.wheel_radius_m", 2.2e-313),
        ("vehicle.max_wheel_speed_rpm", 5e-324),  # the smallest double above 0
        ("vehicle.length_m", 1e5),
    ],
)
async def test_a_vehicle_outside_its_physical_range_is_422_naming_the_field(
    client: AsyncRoadheaderClient, planner: str, path: str, value: float
) -> None:
    response = await raw(client).post(f"/v1/plans?planner={planner}", json=_with(path, value))
    assert response.status_code == 422, response.text
    problem = response.json()
    assert problem["type"] == PROBLEM_BASE + "invalid-input"
    assert [e["field"] for e in problem["errors"]] == [path], problem


@pytest.mark.parametrize(
    ("content", "field"),
    [
        (b'{"start": {"x_m": 1e999, "y_m": 0, "heading_deg": 90}}', "start.x_m"),
        (b'{"start": {"x_m": NaN, "y_m": 0, "heading_deg": 90}}', "start.x_m"),
        (b'{"start": {"x_m": 0.8, "y_m": -Infinity, "heading_deg": 90}}', "start.y_m"),
        (b'{"start": {"x_m": 0.8, "y_m": 0', "body"),
        (b"", "body"),
        (b"[1, 2]", "body"),
        (b"\xff\xfe{}", "body"),
        (b'{"roadway": {}}', "start"),
    ],
)
async def test_malformed_and_non_finite_json_is_422(
    client: AsyncRoadheaderClient, content: bytes, field: str
) -> None:
    response = await raw(client).post(
        "/v1/plans", content=content, headers={"content-type": "application/json"}
    )
    assert response.status_code == 422, response.text
    problem = response.json()
    assert problem["type"] == PROBLEM_BASE + "invalid-input"
    assert field in [e["field"] for e in problem["errors"]], problem


async def test_an_infeasible_plan_is_422_with_the_blocking_requirements(
    client: AsyncRoadheaderClient,
) -> None:
    body = _with("requirements.head_may_cross_centre_line", False)
    with pytest.raises(ProblemError) as info:
        await client.plan(body)
    problem = info.value
    assert problem.status == 422
    assert problem.kind == "plan-infeasible"
    assert problem.detail is not None and problem.detail.startswith("no plan meets")
    assert problem.blocking
    requirements = {b.requirement for b in problem.blocking}
    assert requirements <= {
        "requirements.terminal_lateral_tol_m",
        "requirements.terminal_heading_tol_deg",
        "requirements.head_may_cross_centre_line",
        "limits.max_steps",
    }
    for b in problem.blocking:
        assert b.message


async def test_problem_types_are_distinct_per_case(client: AsyncRoadheaderClient) -> None:
    not_found = await raw(client).get("/v1/nothing-here")
    wrong_method = await raw(client).get("/v1/plans")
    no_session = await raw(client).get("/v1/sessions/ses-unknown")
    kinds = [r.json()["type"].rsplit("/", 1)[-1] for r in (not_found, wrong_method, no_session)]
    assert [r.status_code for r in (not_found, wrong_method, no_session)] == [404, 405, 404]
    assert kinds == ["not-found", "method-not-allowed", "session-not-found"]
