"""Surge-Spiral on synthetic fields with the scripted robot."""

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from gsl_scripted_robot import ScriptedRobot, run, uniform_wind  # noqa: E402

from plumebench.algorithms.interface import make
from plumebench.algorithms.motion import SquareSpiral, spiral_leg_lengths

START = (5.0, 5.0, math.pi)


def gas_at_start(x, y, t):
    return 5.0 if math.hypot(x - START[0], y - START[1]) < 0.3 else 0.0


def sent_in_state(log, state):
    """Distinct goals sent while the algorithm was in ``state``, in order."""
    out = []
    for s, goal in log:
        if s == state and goal is not None and (not out or out[-1] != goal):
            out.append(goal)
    return out


def test_spiral_leg_lengths():
    lengths = spiral_leg_lengths(1.0, 0.4)
    assert [round(next(lengths), 9) for _ in range(7)] == [1.0, 1.4, 1.4, 1.8, 1.8, 2.2, 2.2]


def test_square_spiral_vertices_turn_right():
    s = SquareSpiral((0.0, 0.0), 0.0, 1.0, 0.4)
    pts = [s.next_vertex()[0] for _ in range(4)]
    expected = [(0.0, -1.0), (-1.4, -1.0), (-1.4, 0.4), (0.4, 0.4)]
    for p, e in zip(pts, expected):
        assert p == pytest.approx(e, abs=1e-12)


def test_miss_does_not_stop_the_surge_then_the_spiral_legs_grow():
    robot = ScriptedRobot(gas_at_start, uniform_wind(0.5, 0.0), start=START)
    algo = make("surge-spiral", {}, seed=0)
    log = []
    run(algo, robot, timeout=40.0, on_tick=lambda a, r: log.append((a.current_state, a.goal)))
    # The surge leaves the gas after 0.3 m but runs its full 1 m upwind (-x).
    (g0, status0) = robot.goals[0]
    assert g0 == pytest.approx((4.0, 5.0)) and status0 == "reached"
    spiral = sent_in_state(log, "spiral")
    assert len(spiral) >= 6
    pts = [(4.0, 5.0)] + spiral
    legs = [math.dist(a, b) for a, b in zip(pts, pts[1:])]
    assert legs[:6] == pytest.approx([1.0, 1.4, 1.4, 1.8, 1.8, 2.2], abs=1e-9)
    # Clockwise: each leg turns 90 degrees right of the one before.
    for a, b, c in zip(pts, pts[1:], pts[2:]):
        cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        dot = (b[0] - a[0]) * (c[0] - b[0]) + (b[1] - a[1]) * (c[1] - b[1])
        assert cross < 0 and abs(dot) < 1e-9
    # No stop-and-measure between the spiral legs.
    first = next(i for i, (s, _) in enumerate(log) if s == "spiral")
    assert all(s == "spiral" for s, _ in log[first:])


def test_gas_interrupts_the_spiral():
    # A patch on the third spiral side (x = 5.4 from y = 6 down to 4.6).
    patch = (5.4, 5.3)

    def gas(x, y, t):
        return 5.0 if math.hypot(x - patch[0], y - patch[1]) < 0.3 else gas_at_start(x, y, t)

    robot = ScriptedRobot(gas, uniform_wind(0.5, 0.0), start=START)
    algo = make("surge-spiral", {}, seed=0)
    log = []
    run(algo, robot, timeout=40.0,
        on_tick=lambda a, r: log.append((a.current_state, (r.x, r.y), r.cancels)))
    i = next(i for i, (s, _, _) in enumerate(log) if s == "spiral")
    j = next(j for j in range(i, len(log)) if log[j][0] != "spiral")
    assert log[j][0] == "stop_and_measure"
    assert log[j][2] == log[j - 1][2] + 1                    # the spiral goal was cancelled
    assert math.dist(log[j][1], patch) < 0.3                 # inside the patch
    assert "surge" in {s for s, _, _ in log[j:]}             # and the plume is followed again


def test_new_hits_restart_the_surge_without_resampling_the_wind():
    # A gas strip along y = 5; after t = 3 s the air turns to blow towards +y, which a
    # resampled surge would follow (-y).  Hits must keep restarting the -x surge instead.
    strip = lambda x, y, t: 5.0 if 2.0 <= x <= 9.0 and abs(y - 5.0) < 0.4 else 0.0  # noqa
    wind = lambda x, y, t: (0.5, 0.0) if t < 3.0 else (0.0, 0.5)  # noqa: E731
    robot = ScriptedRobot(strip, wind, start=(8.5, 5.0, math.pi))
    algo = make("surge-spiral", {}, seed=0)
    log = []
    run(algo, robot, timeout=40.0, stop=lambda r: r.x < 1.5,
        on_tick=lambda a, r: log.append((r.time, a.current_state, (r.x, r.y))))
    first = next(i for i, (_, s, _) in enumerate(log) if s == "surge")
    in_strip = [e for e in log[first:] if e[2][0] >= 2.0]
    assert all(s == "surge" for _, s, _ in in_strip)           # never stopped to measure
    surge_goals = [g for g, _ in robot.goals]
    assert len(surge_goals) >= 6                               # restarted again and again
    assert all(g[1] == pytest.approx(5.0, abs=1e-9) for g in surge_goals)
    # Each restart is a full step ahead of where the robot was when it was issued.
    xs = [g[0] for g in surge_goals]
    assert all(b < a for a, b in zip(xs, xs[1:]))
    assert robot.x < 1.5            # it ran past the strip's end on the last restart


def test_an_obstacle_stops_the_surge_and_the_wind_is_measured_again():
    strip = lambda x, y, t: 5.0 if abs(y - 5.0) < 0.4 else 0.0  # noqa: E731
    robot = ScriptedRobot(strip, uniform_wind(0.5, 0.0), start=(6.0, 5.0, math.pi),
                          boxes=[((3.0, 4.0), (3.5, 6.0))])
    algo = make("surge-spiral", {}, seed=2)
    log = []
    run(algo, robot, timeout=30.0, on_tick=lambda a, r: log.append((a.current_state, r.x)))
    failed = [g for g, st in robot.goals if st == "failed"]
    assert failed, "the surge never hit the obstacle"
    # The first measurement after the start happens in front of the obstacle.
    states = [s for s, _ in log]
    first_surge = states.index("surge")
    k = states.index("stop_and_measure", first_surge)
    assert 3.5 + 0.2 <= log[k][1] <= 3.5 + 0.2 + 0.45
    assert robot.failed_then_resent() == []
