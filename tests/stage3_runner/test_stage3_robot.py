"""Ground robot kinematics and the robot interface of algorithms/interface.py."""

from __future__ import annotations

import math

import pytest

from plumebench.algorithms.interface import GasReading, wind_reading
from plumebench.stage3_player.navigation import NavMap
from plumebench.stage3_player.robot import GroundRobot
from stage3_synthetic import SyntheticPlayer


@pytest.fixture(scope="module")
def nav():
    p = SyntheticPlayer()
    return NavMap(p.grid, p.occupancy, 0.25, 0.5)


class CountingSensors:
    """Records the sample() calls and returns one reading per call."""

    def __init__(self):
        self.calls = []

    def sample(self, t_prev, t_now, p_prev, p_now):
        self.calls.append((t_prev, t_now, p_prev, p_now))
        return [GasReading(t_now, 1.0)], [wind_reading(t_now, 1.0, 0.0)]


def test_straight_drive_at_max_speed(nav):
    robot = GroundRobot(nav, (1.0, 3.0, 0.0), max_speed=0.4, max_angular_speed=1.0, control_rate=10)
    assert robot.nav_status == "idle" and robot.time == 0.0
    robot.navigate_to((3.0, 3.0))
    ticks = 0
    while robot.nav_status == "active":
        robot.advance()
        ticks += 1
    assert robot.nav_status == "reached"
    assert ticks == 50  # 2 m at 0.4 m/s = 5 s at 10 Hz
    assert robot.time == pytest.approx(5.0)
    assert robot.distance == pytest.approx(2.0)
    assert robot.pose == pytest.approx((3.0, 3.0, 0.0))


def test_turn_in_place_then_drive(nav):
    robot = GroundRobot(nav, (3.0, 3.0, 0.0), max_speed=0.4, max_angular_speed=0.5, control_rate=10)
    robot.navigate_to((2.0, 3.0))  # behind: turn pi at 0.5 rad/s (6.28 s), then 1 m (2.5 s)
    robot.advance()
    assert robot.pose[:2] == (3.0, 3.0)  # still turning
    assert abs(robot.pose[2]) == pytest.approx(0.05)  # turned 0.5 rad/s x 0.1 s
    while robot.nav_status == "active":
        robot.advance()
    expected = math.pi / 0.5 + 1.0 / 0.4
    assert robot.time == pytest.approx(math.ceil(expected * 10) / 10)
    assert abs(robot.pose[2]) == pytest.approx(math.pi)
    assert robot.distance == pytest.approx(1.0)


def test_cancel_stops_and_new_goal_replaces(nav):
    robot = GroundRobot(nav, (1.0, 1.0, 0.0))
    robot.navigate_to((5.0, 1.0))
    for _ in range(10):
        robot.advance()
    x = robot.pose[0]
    robot.cancel()
    assert robot.nav_status == "cancelled"
    robot.advance()
    assert robot.pose[0] == x
    robot.navigate_to((1.0, 4.0))
    robot.navigate_to((1.0, 1.5))  # replaces the previous goal
    while robot.nav_status == "active":
        robot.advance()
    assert robot.pose[:2] == pytest.approx((1.0, 1.5))
    assert robot.n_goals == 3 and robot.n_failed_goals == 0


def test_interface_members_and_reading_buffers(nav):
    sensors = CountingSensors()
    robot = GroundRobot(nav, (1.0, 1.0, 0.0), sensors=sensors)
    assert sensors.calls[0][:2] == (-1.0, 0.0)  # the t = 0 samples
    for name in ("time", "pose", "nav_status", "bounds", "gas_readings", "wind_readings", "navigate_to",
                 "cancel", "is_reachable", "is_free"):
        assert hasattr(robot, name)
    assert robot.bounds == ((-0.2, -0.2), (pytest.approx(10.2), pytest.approx(6.2)))
    robot.advance()
    robot.advance()
    gas = robot.gas_readings()
    assert [g.time for g in gas] == pytest.approx([0.0, 0.1, 0.2])
    assert robot.gas_readings() == []  # drained
    assert len(robot.wind_readings()) == 3
    assert robot.is_free((1.0, 1.0)) and not robot.is_free((0.1, 1.0))
    assert robot.is_reachable((8.0, 5.0)) and not robot.is_reachable((20.0, 5.0))
