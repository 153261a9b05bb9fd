"""Course geometry, collisions and file validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from study.course import COURSES, CourseError, default_course, footprint_points, parse_course

COURSE = default_course()


def test_default_course_geometry() -> None:
    c = COURSE
    assert c.name == "s-corridor"
    assert c.length == pytest.approx(1.4 + math.pi + 0.8 + math.pi + 1.6)
    # The centreline is continuous in position and heading across pieces (G1).
    for a, b in zip(c.pieces, c.pieces[1:], strict=False):
        end = a.pose_at(a.length)
        assert np.allclose(end[:2], (b.x0, b.y0), atol=1e-12)
        assert math.isclose(math.cos(end[2]), math.cos(b.heading0), abs_tol=1e-12)
        assert math.isclose(math.sin(end[2]), math.sin(b.heading0), abs_tol=1e-12)
    # The second turn ends heading east again, 4 m north of the start.
    x, y, h = c.pose_at(c.length)
    assert (x, y) == pytest.approx((1.8, 4.0))
    assert math.cos(h) == pytest.approx(1.0)


@given(st.floats(0.05, 10.0), st.floats(-0.5, 0.5))
def test_locate_inverts_the_centreline(station: float, offset: float) -> None:
    x, y, h = COURSE.pose_at(station)
    px, py = x - offset * math.sin(h), y + offset * math.cos(h)
    s, lat = COURSE.locate(px, py)
    assert s == pytest.approx(station, abs=1e-9)
    assert lat == pytest.approx(offset, abs=1e-9)
    hint = COURSE.piece_index(station)
    for near in (hint, max(0, hint - 1)):
        assert COURSE.locate(px, py, near) == pytest.approx((s, lat), abs=1e-9)


@pytest.mark.parametrize(
    ("station", "offset", "radius", "expected"),
    [
        (0.9, 0.0, 0.13, None),  # free corridor
        (0.9, 0.43, 0.13, "wall"),  # 0.43 + 0.13 > 0.55: touches the left wall
        (0.9, 0.41, 0.13, None),
        (0.9, -0.43, 0.13, "wall"),
        (0.1, 0.0, 0.13, "wall"),  # the back wall at station 0
        (10.0, 0.0, 0.13, "wall"),  # the end wall
        (2.97, -0.35, 0.13, "box-A"),  # box-A stands at the outer wall of the first turn
        (2.97, 0.0, 0.13, None),
        (4.94, 0.35, 0.13, "box-B"),  # box-B on the left (south) of the westward straight
        (4.94, -0.3, 0.13, None),
    ],
)
def test_collisions_on_constructed_cases(
    station: float, offset: float, radius: float, expected: str | None
) -> None:
    x, y, h = COURSE.pose_at(station)
    px, py = x - offset * math.sin(h), y + offset * math.cos(h)
    assert COURSE.circle_hit(px, py, radius) == expected
    assert COURSE.circle_hit(px, py, radius, COURSE.piece_index(station)) == expected


def test_obstacle_distance() -> None:
    box = COURSE.obstacles[0]  # x 2.30..2.55, y 0.80..1.20
    assert box.distance(2.4, 1.0) == 0.0
    assert box.distance(2.0, 1.0) == pytest.approx(0.30)
    assert box.distance(2.0, 0.4) == pytest.approx(math.hypot(0.3, 0.4))


def test_footprint_covers_robots_and_object() -> None:
    q = (0.575, 0.0, 0.0, 0.0, 0.0, 0.0)
    discs = footprint_points(q, 0.13, 0.15, 0.10)
    assert [d[0] for d in discs] == ["robot 1", "robot 2", "object", "object", "object"]
    assert discs[2][1:3] == pytest.approx((0.2875, 0.0))
    assert discs[3][1:3] == pytest.approx((0.4375, 0.0))


def test_route_keeps_a_robot_clear_up_to_the_finish() -> None:
    route = COURSE.route()
    for x, y in route.tolist():
        station, _ = COURSE.locate(x, y)
        if station <= COURSE.finish_station:
            assert COURSE.circle_hit(x, y, 0.13) is None, (x, y)


GOOD = (COURSES / "s-corridor.toml").read_text()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("width = 1.1", "width = -1"), r"course.width: must be > 0"),
        (("width = 1.1", "width = 'wide'"), r"course.width: must be a number"),
        (("straight = 0.8", "straight = 0"), r"centerline\[2\].straight: must be > 0"),
        (
            ("arc_radius = 1.0\nturn_deg = 180.0", "arc_radius = 0.4\nturn_deg = 180.0"),
            r"centerline\[1\].arc_radius: must exceed half",
        ),
        (("finish = 9.4", "finish = 99"), r"stations: need 0 < start < line2"),
        (("line2 = 2.2", "line2 = 0.2"), r"stations: need"),
        (
            ("[2.30, 0.80], [2.55, 0.80]", "[2.55, 0.80], [2.30, 0.80]"),
            r"obstacles\[0\].polygon: must be convex",
        ),
        (
            ("[0.0, 0.0], [2.2, 0.05]", "[0.0, 0.9], [2.2, 0.05]"),
            r"route.offsets\[0\]: offset must be inside",
        ),
        (
            ("[[centerline]]\nstraight = 1.4", "[[centerline]]\nbend = 1.4"),
            r"centerline\[0\]: needs 'straight'",
        ),
        (('name = "s-corridor"', "name = "), r"not valid TOML"),
        (("width = 1.1", "width = 1.1\nwidht = 1.2"), r"widht: unknown key"),
        (("finish = 9.4", "finish = 9.4\nfinsh = 9.5"), r"stations.finsh: unknown key"),
        (("width = 1.1", "width = true"), r"course.width: must be a number"),
        (
            ("[[centerline]]\nstraight = 1.4", "[[centerline]]\nstraight = 1.4\nturn_deg = 5"),
            r"centerline\[0\].turn_deg: unknown key",
        ),
    ],
)
def test_bad_course_files_name_the_entry(edit: tuple[str, str], message: str) -> None:
    old, new = edit
    assert old in GOOD
    with pytest.raises(CourseError, match=message):
        parse_course(GOOD.replace(old, new, 1))


def test_missing_course_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from study.course import load_course

    with pytest.raises(CourseError, match="cannot read"):
        load_course(tmp_path / "nope.toml")
