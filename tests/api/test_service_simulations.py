"""POST /v1/simulations: the closed loop with its per-step series and metrics."""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Any

import pytest

from api.client import AsyncRoadheaderClient, ProblemError
from api.schemas import MAX_SIMULATION_STEPS
from tests.api.conftest import TRACKING_PLAN_REQUEST, raw, service

pytestmark = pytest.mark.anyio

BODY: dict[str, Any] = {
    "plan_request": TRACKING_PLAN_REQUEST,
    "filter": {"kind": "svd-ukf"},
    "noise": {"slip_mode": "random"},
    "seed": 4,
    "max_steps": 25,
}
CONTRACT_METRICS = {
    "converged_step",
    "residual_lateral_m",
    "residual_along_m",
    "residual_heading_deg",
    "mean_step_m",
    "rms_lateral_m",
    "derived_area_m2",
    "replans",
}


@pytest.fixture(scope="module")
async def client(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[AsyncRoadheaderClient]:
    async with service(tmp_path_factory.mktemp("simulations"), warm_steps=(20,)) as c:
        yield c


async def test_a_simulation_returns_the_series_and_the_metrics(
    client: AsyncRoadheaderClient,
) -> None:
    response = await raw(client).post("/v1/simulations", json=BODY)
    assert response.status_code == 200, response.text
    data = response.json()
    assert set(data["metrics"]) >= CONTRACT_METRICS
    assert len(data["steps"]) == 25
    assert [s["k"] for s in data["steps"]] == list(range(1, 26))
    first = data["steps"][0]
    assert {"true_pose", "measured_pose", "estimate", "reference", "true_error", "command"} <= set(
        first
    )
    assert data["plan"]["metrics"]["transition_steps"] > 0
    # seeded: the same body gives the same run
    again = await client.simulate(BODY)
    assert again.metrics.model_dump() == data["metrics"]
    assert again.metrics.rms_lateral_m < 1.5
    assert 0.0 < again.metrics.mean_step_m <= 0.8 + 1e-9


async def test_a_clean_run_converges(client: AsyncRoadheaderClient) -> None:
    body = {
        "plan_request": TRACKING_PLAN_REQUEST,
        "filter": {"kind": "none"},
        "noise": {"slip_mode": "nominal", "measurement_noise": False},
        "max_steps": 40,
    }
    out = await client.simulate(body)
    assert out.metrics.converged_step is not None
    assert out.metrics.residual_lateral_m < 0.05


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"max_steps": MAX_SIMULATION_STEPS + 1}, "max_steps"),
        ({"max_steps": 0}, "max_steps"),
        ({"seed": -1}, "seed"),
        ({"noise": {"slip_mode": "chaos"}}, "noise.slip_mode"),
        ({"noise": {"slip_low": 0.3, "slip_high": 0.1}}, "noise.slip_high"),
        ({"plan_request": {"start": {"x_m": 0.8, "y_m": 0.0}}}, "plan_request.start.heading_deg"),
    ],
)
async def test_invalid_simulations_are_422_naming_the_field(
    client: AsyncRoadheaderClient, patch: dict[str, Any], field: str
) -> None:
    with pytest.raises(ProblemError) as info:
        await client.simulate({**BODY, **patch})
    assert info.value.status == 422
    assert field in info.value.fields
