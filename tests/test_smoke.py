"""The package imports and the worked example's geometry is what docs/model.md says."""

from tests.common import ROADWAY, WORKED_EXAMPLE_START


def test_worked_example_is_left_of_the_line_heading_away() -> None:
    _, d, th = ROADWAY.pose_to_road(WORKED_EXAMPLE_START.as_tuple())
    assert abs(d - 1.2) < 1e-12  # x = 0.8 is 1.2 m left of x = 2 when looking along +Y
    assert th > 0  # 95 deg is 5 deg counter-clockwise of the line: pointing further left
