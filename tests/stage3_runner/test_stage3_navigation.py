"""Planner quality, obstacle avoidance and reachability on the central-obstacle room."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from plumebench.errors import ConfigError
from plumebench.stage3_player.navigation import NavMap, polyline_length
from plumebench.stage3_player.robot import GroundRobot

RADIUS = 0.25
BOX = ((4.0, 2.0), (5.0, 4.0))


@pytest.fixture(scope="module")
def room(request):
    from stage3_synthetic import SyntheticPlayer
    p = SyntheticPlayer(obstacle=True)
    return NavMap(p.grid, p.occupancy, RADIUS, 0.5)


def rounded_box(lo, hi, r, n_arc=400):
    """Boundary points of the box [lo, hi] grown by a disc of radius r (on the arcs)."""
    pts = []
    for (cx, cy), a0 in (((hi[0], hi[1]), 0.0), ((lo[0], hi[1]), 0.5 * math.pi),
                         ((lo[0], lo[1]), math.pi), ((hi[0], lo[1]), 1.5 * math.pi)):
        for a in np.linspace(a0, a0 + 0.5 * math.pi, n_arc):
            pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
    return np.array(pts)


def shortest_around_convex(a, b, poly):
    """Shortest path a -> b around one convex obstacle whose straight segment a-b it blocks:
    the shorter of the two chains of the convex hull of the obstacle plus a and b."""
    pts = np.vstack([poly, a, b])
    hull = ConvexHull(pts).vertices.tolist()  # counter-clockwise
    ia, ib = hull.index(len(pts) - 2), hull.index(len(pts) - 1)
    def chain(i, j):
        idx = [hull[i]]
        while i != j:
            i = (i + 1) % len(hull)
            idx.append(hull[i])
        return polyline_length(pts[idx])
    return min(chain(ia, ib), chain(ib, ia))


def test_hull_helper_matches_the_tangent_formula():
    # (2, 3) -> (7, 3) over the top: two tangents, two arcs of the corner circles, the top edge.
    a, c, r = np.array([2.0, 3.0]), np.array([4.0, 4.0]), RADIUS
    d = np.linalg.norm(a - c)
    tangent = math.sqrt(d * d - r * r)
    tangent_angle = math.atan2(a[1] - c[1], a[0] - c[0]) % (2 * math.pi) - math.acos(r / d)
    arc = r * (tangent_angle - 0.5 * math.pi)
    by_hand = 2 * tangent + 2 * arc + 1.0
    assert shortest_around_convex((2, 3), (7, 3), rounded_box(*BOX, r)) == pytest.approx(by_hand, rel=1e-5)


@pytest.mark.parametrize("a, b", [((2.0, 3.0), (7.0, 3.0)), ((9.2, 2.1), (0.5, 3.0)),
                                  ((4.5, 1.0), (4.5, 5.0)), ((3.0, 2.5), (6.5, 4.2))])
def test_path_around_the_central_obstacle_is_near_optimal(room, a, b):
    optimal = shortest_around_convex(a, b, rounded_box(*BOX, RADIUS))
    length = room.path_length(a, b)
    assert optimal < length <= 1.05 * optimal
    # Line-of-sight pruning keeps only a few corner waypoints, not a staircase.
    assert len(room.plan(a, b)) <= 8


def test_free_straight_line_is_exact(room):
    path = room.plan((1.0, 1.0), (8.5, 1.3))
    assert len(path) == 2
    assert polyline_length(path) == pytest.approx(math.hypot(7.5, 0.3), rel=1e-12)


def _inflated_at(nav, pts):
    idx = np.floor((pts - nav.origin) / nav.cell_size).astype(int)
    return nav.inflated[idx[:, 0], idx[:, 1]]


def test_paths_never_cross_inflated_cells(room):
    rng = np.random.default_rng(5)
    (x0, y0), (x1, y1) = room.bounds
    n_checked = 0
    while n_checked < 40:
        a, b = rng.uniform((x0, y0), (x1, y1), size=(2, 2))
        if not (room.is_free(a) and room.is_free(b)):
            continue
        path = room.plan(a, b)
        assert path is not None
        for p, q in zip(path[:-1], path[1:]):
            s = np.linspace(0, 1, max(2, int(np.hypot(*(q - p)) / (room.cell_size / 20))))
            pts = p + s[:, None] * (q - p)
            assert not _inflated_at(room, pts).any()
            # geometric clearance from the box: at least the radius minus one cell diagonal
            dx = np.maximum(np.maximum(BOX[0][0] - pts[:, 0], pts[:, 0] - BOX[1][0]), 0)
            dy = np.maximum(np.maximum(BOX[0][1] - pts[:, 1], pts[:, 1] - BOX[1][1]), 0)
            assert np.hypot(dx, dy).min() >= RADIUS - room.cell_size / math.sqrt(2)
        n_checked += 1


def test_robot_following_a_path_stays_free(room):
    robot = GroundRobot(room, (9.2, 2.1, math.pi), max_speed=0.4, max_angular_speed=1.0)
    robot.navigate_to((0.5, 3.0))
    assert robot.nav_status == "active"
    positions = []
    while robot.nav_status == "active" and robot.tick < 5000:
        robot.advance()
        positions.append((robot.x, robot.y))
    assert robot.nav_status == "reached"
    assert robot.pose[:2] == pytest.approx((0.5, 3.0))
    assert not _inflated_at(room, np.array(positions)).any()
    assert robot.distance == pytest.approx(room.path_length((9.2, 2.1), (0.5, 3.0)), rel=1e-9)


def test_unreachable_goals_are_refused(room):
    start = (1.0, 1.0)
    for goal in [(4.5, 3.0),      # inside the box
                 (4.5, 4.1),      # in the inflated margin of the box
                 (0.1, 3.0),      # in the inflated margin of the wall
                 (12.0, 3.0),     # outside the map
                 (math.nan, 1.0)]:
        assert not room.is_reachable(start, goal)
        assert room.plan(start, goal) is None
        assert room.path_length(start, goal) == math.inf
    robot = GroundRobot(room, (1.0, 1.0, 0.0))
    robot.navigate_to((4.5, 3.0))
    assert robot.nav_status == "failed"
    robot.advance()
    assert robot.pose[:2] == (1.0, 1.0) and robot.distance == 0.0


def test_disconnected_region_is_free_but_not_reachable():
    from stage3_synthetic import SyntheticPlayer
    p = SyntheticPlayer()
    occ = p.occupancy.copy()
    c = p.grid.centers()
    occ[(c[..., 0] > 6.0) & (c[..., 0] < 6.2)] = 1  # a full-height wall across the room
    nav = NavMap(p.grid, occ, RADIUS, 0.5)
    assert nav.is_free((8.0, 3.0)) and nav.is_free((2.0, 3.0))
    assert not nav.is_reachable((2.0, 3.0), (8.0, 3.0))
    assert nav.is_reachable((2.0, 3.0), (5.0, 5.0))
    robot = GroundRobot(nav, (2.0, 3.0, 0.0))
    assert robot.is_free((8.0, 3.0)) and not robot.is_reachable((8.0, 3.0))


def test_height_band_ignores_the_floor_slab_and_high_obstacles():
    from stage3_synthetic import SyntheticPlayer
    p = SyntheticPlayer()
    occ = p.occupancy.copy()
    c = p.grid.centers()
    shelf = (c[..., 0] > 2) & (c[..., 0] < 3) & (c[..., 1] > 2) & (c[..., 1] < 3) & (c[..., 2] > 1.0) \
        & (c[..., 2] < 1.2)
    occ[shelf] = 1  # above the robot: no obstacle for it
    low = (c[..., 0] > 6) & (c[..., 0] < 7) & (c[..., 1] > 2) & (c[..., 1] < 3) & (c[..., 2] < 0.3)
    occ[low] = 1  # low box: blocks
    nav = NavMap(p.grid, occ, RADIUS, 0.5)
    assert nav.is_free((2.5, 2.5))  # the floor slab (z < 0) is below the band
    assert not nav.is_free((6.5, 2.5))
    with pytest.raises(ConfigError, match="sensor_height"):
        NavMap(p.grid, occ, RADIUS, 9.0, floor_height=8.0)
