"""A plan's swept region: skipped overlays and the region computed on first read are exact."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import shapely

from planner.planning.geometry import area_metrics, swept_region
from planner.planning.search import plan
from tests.common import ROADWAY, VEHICLE, request, request_in_road_frame

SNAPPED_TOL_M2 = 1e-6
"""The area metrics' overlays snap-round on a ~0.93 nm grid (see test_geometry.py)."""


@pytest.fixture(scope="module")
def clean_plan():  # type: ignore[no-untyped-def]
    """A plan that cuts nothing: 0.4 m off the line, heading 2 deg away."""
    return plan(request_in_road_frame(0.0, 0.4, 2.0))


def test_a_plan_that_cuts_nothing_computes_its_region_on_first_read(clean_plan) -> None:  # type: ignore[no-untyped-def]
    p = plan(clean_plan.request)  # a fresh plan: nothing has read its region yet
    assert p.metrics.derived_area_m2 == 0.0
    assert not p.metrics.swept.computed
    region = p.swept_region
    assert p.metrics.swept.computed
    # the region of the plan's own steps, computed independently of the plan
    direct = swept_region(p.request.start.as_tuple(), p.v, p.omega, VEHICLE)
    assert region.equals_exact(direct, 0.0)
    assert p.metrics.swept_area_m2 == float(direct.area)


def test_the_overlays_a_plan_skips_would_give_zero(clean_plan) -> None:  # type: ignore[no-untyped-def]
    m = area_metrics(clean_plan.swept_region, clean_plan.request.start.as_tuple(), ROADWAY, VEHICLE)
    assert m.derived_area_m2 == pytest.approx(0.0, abs=SNAPPED_TOL_M2)
    assert m.overcut_left_m2 == pytest.approx(0.0, abs=SNAPPED_TOL_M2)
    assert m.overcut_right_m2 == pytest.approx(0.0, abs=SNAPPED_TOL_M2)
    corridor = ROADWAY.corridor(-50.0, 50.0)
    assert float(shapely.difference(clean_plan.swept_region, corridor).area) < 1e-9


def test_a_plan_that_cuts_computes_its_region_to_score_it() -> None:
    p = plan(request())  # the worked example cuts about 2.3 m^2
    assert p.metrics.swept.computed
    m = area_metrics(p.swept_region, p.request.start.as_tuple(), ROADWAY, VEHICLE)
    assert p.metrics.derived_area_m2 == m.derived_area_m2 > 1.0


def test_pickling_a_plan_carries_its_region(clean_plan) -> None:  # type: ignore[no-untyped-def]
    p = plan(clean_plan.request)
    assert not p.metrics.swept.computed
    there = pickle.loads(pickle.dumps(p))
    assert p.metrics.swept.computed  # pickling computed it once, here
    assert there.metrics.swept.computed
    assert there.swept_region.equals_exact(p.swept_region, 0.0)
    assert there.metrics.swept_area_m2 == p.metrics.swept_area_m2
    assert there == p  # the region is a function of the request and the steps


@pytest.mark.parametrize("seed", range(3))
def test_every_plan_scores_as_its_region_does(seed: int) -> None:
    """Whether the overlays ran or were skipped, the areas are the region's."""
    rng = np.random.default_rng(seed)
    for _ in range(6):
        req = request_in_road_frame(
            float(rng.uniform(-5, 5)), float(rng.uniform(-1.3, 1.3)), float(rng.uniform(-8, 8))
        )
        p = plan(req)
        m = area_metrics(p.swept_region, req.start.as_tuple(), ROADWAY, VEHICLE)
        assert p.metrics.swept_area_m2 == m.swept_area_m2
        assert p.metrics.derived_area_m2 == pytest.approx(m.derived_area_m2, abs=SNAPPED_TOL_M2)
        assert p.metrics.overcut_left_m2 == pytest.approx(m.overcut_left_m2, abs=SNAPPED_TOL_M2)
        assert p.metrics.overcut_right_m2 == pytest.approx(m.overcut_right_m2, abs=SNAPPED_TOL_M2)
