"""Surge-Cast on synthetic fields with the scripted robot."""

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from gsl_scripted_robot import ScriptedRobot, dist, gaussian_plume, run, uniform_wind  # noqa: E402

from plumebench.algorithms.interface import make

SOURCE = (1.0, 5.0)


def test_surges_straight_upwind_and_reaches_the_source():
    # Air blows towards +x through a wide plume; the robot starts on its axis 7 m downwind.
    robot = ScriptedRobot(gaussian_plume(SOURCE, 0.0), uniform_wind(0.5, 0.0),
                          start=(8.0, 5.0, math.pi))
    algo = make("surge-cast", {}, seed=3)
    seen = set()
    run(algo, robot, timeout=120.0, stop=lambda r: dist(r, SOURCE) < 0.5,
        on_tick=lambda a, r: seen.add(a.current_state))
    assert dist(robot, SOURCE) < 0.5
    assert seen == {"stop_and_measure", "surge"}           # never cast, never explored
    xs = [g[0] for g, _ in robot.goals]
    assert all(g[1] == pytest.approx(5.0, abs=1e-9) for g, _ in robot.goals)
    assert all(b < a for a, b in zip(xs, xs[1:]))           # every surge goes upwind (-x)
    assert all(abs(y - 5.0) < 1e-9 for _, _, y in robot.path)
    # 7 m at 0.4 m/s plus one S&M (1.5 s) per 1 m surge.
    assert robot.time < 7.0 / 0.4 + 8 * 1.5 + 2.0


def bent_plume(x, y, t):
    """Gas at y = 4 +- 0.4 for x in [5, 9.5] and at y = 5 +- 0.4 for x in [1, 5]."""
    if 5.0 <= x <= 9.5 and abs(y - 4.0) < 0.4:
        return 5.0
    if SOURCE[0] <= x < 5.0 and abs(y - 5.0) < 0.4:
        return 5.0
    return 0.0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_casts_crosswind_when_the_plume_is_lost_and_regains_it(seed):
    robot = ScriptedRobot(bent_plume, uniform_wind(0.5, 0.0), start=(8.0, 4.0, math.pi))
    algo = make("surge-cast", {}, seed=seed)
    log = []
    n_goals = [0]

    def tick(a, r):
        if len(r.goals) > n_goals[0]:
            n_goals[0] = len(r.goals)
            log.append((a.current_state, r.goals[-1][0], (r.x, r.y)))

    run(algo, robot, timeout=200.0, stop=lambda r: dist(r, SOURCE) < 0.5, on_tick=tick)
    assert dist(robot, SOURCE) < 0.5
    casts = [(goal, here) for state, goal, here in log if state == "cast"]
    assert casts, "the lost plume was never cast for"
    first_goal, origin = casts[0]
    assert origin[0] < 5.0 + 0.1                        # lost just past the bend
    assert first_goal[0] == pytest.approx(origin[0], abs=1e-9)     # crosswind (wind is +-x)
    assert abs(first_goal[1] - origin[1]) == pytest.approx(1.0, abs=1e-9)
    # After the cast the robot surges again, now on the y = 5 branch.
    i = next(i for i, (state, _, _) in enumerate(log) if state == "cast")
    later_surges = [goal for state, goal, _ in log[i:] if state == "surge"]
    assert later_surges and all(abs(g[1] - 5.0) < 0.4 for g in later_surges)


def test_second_cast_leg_is_twice_as_long_through_the_start():
    # Gas only at the start: one surge, plume lost, cast +-step, then nothing found.
    gas = lambda x, y, t: 5.0 if math.hypot(x - 8.0, y - 5.0) < 0.3 else 0.0  # noqa: E731
    robot = ScriptedRobot(gas, uniform_wind(0.5, 0.0), start=(8.0, 5.0, math.pi))
    algo = make("surge-cast", {"step": 1.0}, seed=5)
    legs = []
    run(algo, robot, timeout=60.0,
        on_tick=lambda a, r: legs.append((a.current_state, a.cast_leg, a.goal)))
    cast_goals = []
    for state, leg, goal in legs:
        if state == "cast" and (not cast_goals or cast_goals[-1] != goal):
            cast_goals.append(goal)
    g1, g2 = cast_goals[:2]
    assert g1[0] == pytest.approx(g2[0]) and abs(g1[1] - g2[1]) == pytest.approx(2.0)
    assert (g1[1] + g2[1]) / 2 == pytest.approx(5.0, abs=0.05)   # symmetric about the start


def test_blocked_surge_is_retried_jittered_and_shorter():
    # A wall 0.6 m upwind: the straight 1 m surge goal is inside it (inflated).
    robot = ScriptedRobot(lambda x, y, t: 5.0, uniform_wind(0.5, 0.0), start=(5.0, 5.0, math.pi),
                          boxes=[((3.6, 4.5), (4.4, 5.5))])
    algo = make("surge-cast", {}, seed=11)
    run(algo, robot, timeout=5.0, stop=lambda r: len(r.goals) > 0)
    (gx, gy), _ = robot.goals[0]
    d = math.hypot(gx - 5.0, gy - 5.0)
    assert not robot._inside_box((gx, gy))
    assert d < 1.0 - 1e-9 and d == pytest.approx(round(d / 0.05) * 0.05, abs=1e-9)
    assert abs(gy - 5.0) > 1e-6                    # heading jittered off pure upwind
    heading = math.atan2(gy - 5.0, gx - 5.0)
    off_upwind = abs(math.atan2(math.sin(heading - math.pi), math.cos(heading - math.pi)))
    assert off_upwind <= 1.6 + 1e-9


def test_gas_without_wind_inspects_and_a_lost_plume_is_then_cast_for():
    # Gas only at the start; the wind is too weak (0.1 < 0.3 m/s) for the first 2 s.
    gas = lambda x, y, t: 5.0 if math.hypot(x - 5.0, y - 5.0) < 0.3 else 0.0  # noqa: E731
    wind = lambda x, y, t: (0.1, 0.0) if t < 2.0 else (0.5, 0.0)  # noqa: E731
    robot = ScriptedRobot(gas, wind, start=(5.0, 5.0, math.pi))
    algo = make("surge-cast", {}, seed=0)
    sequence = []

    def tick(a, r):
        if not sequence or sequence[-1] != a.current_state:
            sequence.append(a.current_state)

    run(algo, robot, timeout=12.0, on_tick=tick)
    assert sequence[:4] == ["stop_and_measure", "inspection", "stop_and_measure", "cast"]
    assert robot.goals[0][0] == pytest.approx((6.0, 5.0))       # first inspection move (+r, 0)
