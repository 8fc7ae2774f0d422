"""All four algorithms: determinism for a seed, failing navigation, blocked goals."""

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from gsl_scripted_robot import ScriptedRobot, gaussian_plume, run, uniform_wind  # noqa: E402

from plumebench.algorithms.interface import make

NAMES = ["surge-cast", "spiral", "surge-spiral", "particle-filter"]
SOURCE = (1.0, 3.0)
BOX = ((4.0, 2.2), (5.5, 3.8))          # a central obstacle between the start and the source


def meandering_plume(x, y, t):
    # The plume axis swings +-0.8 m with a 40 s period so the trackers lose and regain it.
    shift = 0.8 * math.sin(2 * math.pi * t / 40.0)
    return gaussian_plume((SOURCE[0], SOURCE[1] + shift), 0.0, s0=0.15, spread=0.08)(x, y, t)


def make_robot(fail_goal=None):
    return ScriptedRobot(meandering_plume, uniform_wind(0.5, 0.0), start=(8.5, 3.0, math.pi),
                         bounds=((0.0, 0.0), (10.0, 6.0)), boxes=[BOX], fail_goal=fail_goal)


def trial(name, seed, timeout=150.0, fail_goal=None):
    robot = make_robot(fail_goal)
    algo = make(name, {"stop_and_measure_time": 2.0, "interval_length": 1.0}
                if name == "spiral" else {}, seed=seed)
    run(algo, robot, timeout=timeout)
    return robot, algo


@pytest.mark.parametrize("name", NAMES)
def test_deterministic_for_a_seed(name):
    a_robot, a = trial(name, seed=7)
    b_robot, b = trial(name, seed=7)
    assert a_robot.goals == b_robot.goals and a_robot.path == b_robot.path
    assert a.estimate == b.estimate and a.state() == b.state()
    assert len(a_robot.goals) > 3


def test_particle_filter_depends_on_its_seed():
    _, a = trial("particle-filter", seed=1, timeout=40.0)
    _, b = trial("particle-filter", seed=2, timeout=40.0)
    assert a.particles is not None and b.particles is not None
    assert (a.particles.positions != b.particles.positions).any()


def stuck_zone(goal):
    """Navigation fails for every goal in the band 6 <= x <= 7 (as if the robot got stuck)."""
    return 6.0 <= goal[0] <= 7.0


@pytest.mark.parametrize("name", NAMES)
def test_failed_goals_are_never_resent_unchanged(name):
    robot, algo = trial(name, seed=3, timeout=200.0, fail_goal=stuck_zone)
    failed = [i for i, (_, s) in enumerate(robot.goals) if s == "failed"]
    assert failed, "the scenario did not make navigation fail"
    assert robot.failed_then_resent() == []
    # The search goes on after failures: new goals keep coming.
    assert len(robot.goals) - failed[0] > 3
    assert all(not robot._inside_box(g) for g, _ in robot.goals)


@pytest.mark.parametrize("name", NAMES)
def test_state_is_json_for_logs(name):
    import json
    robot = make_robot()
    algo = make(name, {}, seed=0)
    seen = set()

    def tick(a, r):
        snapshot = a.state()
        json.dumps(snapshot, allow_nan=False)
        seen.add(snapshot["state"])

    run(algo, robot, timeout=60.0, on_tick=tick)
    assert "stop_and_measure" in seen and len(seen) >= 2


def test_random_nearby_goal_box_grows_until_a_goal_is_accepted():
    import numpy as np
    from plumebench.algorithms.motion import random_nearby_goal
    robot = make_robot()                      # at (8.5, 3.0) in a 10 x 6 m map
    draws = []

    def accept(goal):
        draws.append(goal)
        return math.dist(goal, (8.5, 3.0)) > 2.5      # only far goals are acceptable

    goal = random_nearby_goal(robot, np.random.default_rng(0), accept, radius=1.0)
    assert goal is not None and math.dist(goal, (8.5, 3.0)) > 2.5
    # The first 5 draws come from the +-1 m box, the next 5 from +-1.5 m, ...
    assert all(abs(x - 8.5) <= 1.0 and abs(y - 3.0) <= 1.0 for x, y in draws[:5])
    assert all(abs(x - 8.5) <= 1.5 and abs(y - 3.0) <= 1.5 for x, y in draws[5:10])
    assert len(draws) > 10
    assert all(0.0 <= x <= 10.0 and 0.0 <= y <= 6.0 for x, y in draws)
    assert random_nearby_goal(robot, np.random.default_rng(0), lambda g: False,
                              max_draws=50) is None
