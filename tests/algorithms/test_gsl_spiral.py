"""Spiral (Ferri et al.): the Proximity Index, restarts, decay and skipped vertices."""

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from gsl_scripted_robot import ScriptedRobot, dist, run, uniform_wind  # noqa: E402

from plumebench.algorithms.interface import GasReading, make
from plumebench.algorithms.measure import MeasurementWindow, proximity_index

NO_WIND = uniform_wind(0.0, 0.0)


def test_proximity_index_on_a_known_signal():
    # c(t) = t at 10 Hz over a 10 s window starting at t = 0 (readings 0.0 .. 9.9).
    w = MeasurementWindow(0.0, 10.0)
    w.add([GasReading(i / 10, i / 10) for i in range(100)], [])
    assert w.interval_maxima(2.0) == pytest.approx([1.9, 3.9, 5.9, 7.9, 9.9])
    # PI = 0.5 * mean(4.95) + 1.0 * 2 s * (1.9 + 3.9 + 5.9 + 7.9 + 9.9)
    assert proximity_index(w, 0.5, 1.0, 2.0) == pytest.approx(0.5 * 4.95 + 2.0 * 29.5)


def test_spiral_computes_the_pi_of_what_it_measured():
    robot = ScriptedRobot(lambda x, y, t: t, NO_WIND, start=(5.0, 5.0, 0.0))
    algo = make("spiral", {}, seed=0)
    run(algo, robot, timeout=20.0, stop=lambda r: algo.current_state != "stop_and_measure")
    # Readings at t = 0.1 .. 10.0 (the reading of t = 0 predates the search); the reading at
    # t = 10.0 closes the last interval.  Maxima 1.9, 3.9, 5.9, 7.9, 10.0; mean 5.05.
    assert algo.last_pi == pytest.approx(0.5 * 5.05 + 2.0 * (1.9 + 3.9 + 5.9 + 7.9 + 10.0))
    assert algo.pi_ref == algo.last_pi and algo.hits == 1


def test_pi_ref_halves_after_five_misses_and_a_new_spiral_starts():
    start = (5.0, 5.0)
    gas = lambda x, y, t: 5.0 if math.dist((x, y), start) < 0.3 else 1.0  # noqa: E731
    robot = ScriptedRobot(gas, NO_WIND, start=(*start, 0.0), bounds=((-20, -20), (30, 30)))
    algo = make("spiral", {}, seed=0)
    decisions = []      # (pi, pi_ref, spirals started) after each measurement
    decide = algo._decide

    def logged_decide(r):
        decide(r)
        decisions.append((algo.last_pi, algo.pi_ref, algo.spirals_started))

    algo._decide = logged_decide
    run(algo, robot, timeout=250.0, stop=lambda r: algo.hits >= 2)
    pi_high = 0.5 * 5.0 + 2.0 * 5 * 5.0           # at the start: 52.5
    pi_low = 0.5 * 1.0 + 2.0 * 5 * 1.0            # at every vertex: 10.5
    assert decisions[0][0] == pytest.approx(pi_high)
    assert all(d[0] == pytest.approx(pi_low) for d in decisions[1:])
    # Decision 0 sets the reference; misses 1-4 keep it, the 5th halves it, and so on,
    # until 52.5 / 8 < 10.5: that measurement is a hit and starts a new spiral.
    expected = [pi_high] * 5 + [pi_high / 2] * 5 + [pi_high / 4] * 5 + [pi_high / 8] + [pi_low]
    assert [d[1] for d in decisions] == pytest.approx(expected)
    assert [d[2] for d in decisions] == [1] * 16 + [2]
    assert algo.hits == 2


def test_robot_stands_still_at_each_vertex_while_measuring():
    robot = ScriptedRobot(lambda x, y, t: 1.0, NO_WIND, start=(5.0, 5.0, 0.0))
    algo = make("spiral", {"stop_and_measure_time": 2.0, "interval_length": 1.0}, seed=0)
    windows = {}

    def tick(a, r):
        if a.current_state == "stop_and_measure":
            windows.setdefault(a.window.start, set()).add((round(r.x, 9), round(r.y, 9)))

    run(algo, robot, timeout=30.0, on_tick=tick)
    assert len(windows) >= 5
    reached = {(round(g[0], 9), round(g[1], 9)) for g, s in robot.goals if s == "reached"}
    for start, positions in windows.items():
        assert len(positions) == 1                           # no motion during the window
        if start > 0:
            assert positions <= reached                      # measured at a spiral vertex


def test_first_legs_and_unreachable_vertex_skipped():
    # Start (5, 5), yaw 0: diagonal to (5.6, 5.6), then 0.6 m at -45 deg to (6.024, 5.176),
    # then 0.9 m at -135 deg.  A box over the second vertex makes it unreachable.
    v2 = (5.6 + 0.6 * math.cos(-math.pi / 4), 5.6 + 0.6 * math.sin(-math.pi / 4))
    v3 = (v2[0] + 0.9 * math.cos(-3 * math.pi / 4), v2[1] + 0.9 * math.sin(-3 * math.pi / 4))
    robot = ScriptedRobot(lambda x, y, t: 0.0, NO_WIND, start=(5.0, 5.0, 0.0),
                          boxes=[((v2[0] - 0.1, v2[1] - 0.1), (v2[0] + 0.1, v2[1] + 0.1))])
    algo = make("spiral", {"stop_and_measure_time": 1.0, "interval_length": 0.5}, seed=0)
    run(algo, robot, timeout=15.0, stop=lambda r: len(r.goals) >= 2)
    assert robot.goals[0][0] == pytest.approx((5.6, 5.6))
    assert robot.goals[1][0] == pytest.approx(v3)
    assert all(not robot._inside_box(g) for g, _ in robot.goals)


def test_spiral_finds_a_source_in_a_diffusive_field():
    source = (6.0, 6.5)
    gas = lambda x, y, t: 10.0 * math.exp(-math.dist((x, y), source) ** 2 / (2 * 2.0 ** 2))  # noqa
    robot = ScriptedRobot(gas, NO_WIND, start=(3.0, 3.0, 0.0))
    algo = make("spiral", {}, seed=0)
    run(algo, robot, timeout=600.0, stop=lambda r: dist(r, source) < 0.5)
    assert dist(robot, source) < 0.5
    assert algo.hits >= 3
