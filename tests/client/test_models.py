"""The client's request models as a Python caller builds them: nested models, not only JSON."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from roadheader_client.models import MeasurementModel, PlanRequestModel, PoseModel


def test_a_pose_given_by_bearing_nests_as_the_heading_it_became() -> None:
    """pydantic validates a model passed as a field's value again; a pose built from a bearing
    (heading then set too) is still the one pose, not a conflict of both directions."""
    pose = PoseModel(x_m=0.8, y_m=0.0, bearing_deg=355.0)
    request = PlanRequestModel(start=pose)
    assert request.start.heading_deg == 95.0  # 90 - 355, wrapped
    assert request.model_dump()["start"] == {"x_m": 0.8, "y_m": 0.0, "heading_deg": 95.0}
    measurement = MeasurementModel(sequence=1, pose=pose)
    assert measurement.pose.given_deg == ("bearing_deg", 355.0)
    by_heading = PlanRequestModel(start=PoseModel(x_m=0.8, y_m=0.0, heading_deg=95.0))
    assert request.model_dump_json() == by_heading.model_dump_json()  # the same plan id


@pytest.mark.parametrize(
    ("directions", "kind"),
    [
        ({"heading_deg": 95.0, "bearing_deg": 355.0}, "direction_conflict"),
        ({}, "direction_missing"),
    ],
)
def test_a_pose_still_takes_exactly_one_direction(directions: dict[str, float], kind: str) -> None:
    with pytest.raises(ValidationError) as caught:
        PoseModel.model_validate({"x_m": 0.8, "y_m": 0.0, **directions})
    assert [e["type"] for e in caught.value.errors()] == [kind]
