"""Registry, parameter validation, the wind convention and the scenario tables."""

import dataclasses
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from gsl_scripted_robot import ScriptedRobot, run, uniform_wind  # noqa: E402

from plumebench.algorithms.interface import (available, make, param_table, parse_params,
                                             wind_reading)
from plumebench.algorithms.measure import MeasurementWindow, circular_mean
from plumebench.errors import ConfigError

NAMES = ["surge-cast", "spiral", "surge-spiral", "particle-filter"]


def test_all_four_registered():
    assert set(NAMES) <= set(available())


@pytest.mark.parametrize("name", NAMES)
def test_params_are_frozen_dataclasses_with_units(name):
    algo = make(name, {}, seed=0)
    assert dataclasses.is_dataclass(algo.params)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(algo.params, dataclasses.fields(algo.params)[0].name, 1.0)
    for row in param_table(name):
        assert "[" in row["doc"] and "]" in row["doc"], f"{name}.{row['name']} lacks a unit"


def test_unknown_algorithm_lists_valid_names():
    with pytest.raises(ConfigError) as exc:
        make("moth", {}, 0)
    msg = str(exc.value)
    assert "\n" not in msg and "moth" in msg
    for n in NAMES:
        assert n in msg


def test_unknown_parameter_lists_valid_keys():
    with pytest.raises(ConfigError) as exc:
        make("surge-cast", {"stepp": 1.0}, 0, where="exp.toml")
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith("exp.toml: algorithms.surge-cast.stepp: unknown key")
    assert "step" in msg and "gas_threshold" in msg and "stop_and_measure_time" in msg


@pytest.mark.parametrize("name,key,value,word", [
    ("surge-cast", "step", -1.0, "> 0"),
    ("surge-spiral", "gas_threshold", 0.0, "> 0"),
    ("spiral", "decay_factor", 1.5, "< 1"),
    ("particle-filter", "mu", 2.0, "<= 1"),
    ("particle-filter", "n_particles", 3, ">= 10"),
])
def test_out_of_range_states_the_allowed_range(name, key, value, word):
    with pytest.raises(ConfigError) as exc:
        make(name, {key: value}, 0)
    msg = str(exc.value)
    assert "\n" not in msg and f"algorithms.{name}.{key}" in msg and f"must be {word}" in msg


def test_cross_field_rules():
    with pytest.raises(ConfigError, match="interval_length: must be <= stop_and_measure_time"):
        make("spiral", {"stop_and_measure_time": 1.0, "interval_length": 2.0}, 0)
    with pytest.raises(ConfigError, match="wind_interval: must be <= wind_history_time"):
        make("particle-filter", {"wind_history_time": 1.0, "wind_interval": 2.0}, 0)


def test_overrides_are_applied():
    algo = make("particle-filter", {"wind_history_time": 30, "wind_interval": 1.0,
                                    "stop_and_measure_time": 5}, 0)
    assert algo.params.wind_history_time == 30.0 and algo.params.wind_interval == 1.0
    assert algo.params.stop_and_measure_time == 5.0
    assert algo.history._entries.maxlen == 30


def test_wind_convention_at_the_interface():
    # Air moving towards +x comes from -x: upwind heading pi.
    r = wind_reading(0.0, 2.0, 0.0)
    assert r.speed == pytest.approx(2.0) and abs(abs(r.upwind) - math.pi) < 1e-12
    r = wind_reading(0.0, 0.0, 1.0)                 # air towards +y -> upwind -pi/2
    assert r.upwind == pytest.approx(-math.pi / 2)
    r = wind_reading(0.0, -3.0, 4.0)
    assert r.speed == pytest.approx(5.0) and r.upwind == pytest.approx(math.atan2(-4.0, 3.0))


def test_circular_mean_of_upwind_headings_wraps():
    # Headings either side of +-pi average to pi, not 0.
    w = MeasurementWindow(0.0, 1.0)
    w.add([], [wind_reading(0.1, 1.0, 0.1), wind_reading(0.2, 1.0, -0.1)])
    assert abs(abs(w.upwind) - math.pi) < 1e-9
    assert circular_mean([0.1, -0.1, 0.3]) == pytest.approx(0.1, abs=1e-3)
    assert math.isnan(circular_mean([]))


@pytest.mark.parametrize("name", ["surge-cast", "surge-spiral", "particle-filter"])
def test_surge_goes_against_the_air_velocity(name):
    # Uniform gas, air blowing towards -y: the first surge goal is straight towards +y.
    robot = ScriptedRobot(lambda x, y, t: 5.0, uniform_wind(0.0, -1.0), start=(5.0, 2.0, 0.0))
    algo = make(name, {}, seed=1)
    run(algo, robot, timeout=10.0, stop=lambda r: len(r.goals) > 0)
    (gx, gy), _ = robot.goals[0]
    assert gx == pytest.approx(5.0, abs=1e-9) and gy == pytest.approx(3.0, abs=1e-9)


def test_builtin_scenarios_carry_valid_algorithm_tables():
    from plumebench.scenario import builtin_scenarios, load_scenario
    expected = {
        "exp1_weak_unstable": (0.1, 5.0, 30.0, 1.0),
        "exp2_homogeneous_varying": (0.3, 1.0, 15.0, 0.5),
        "exp3_central_obstacle": (0.3, 1.5, 15.0, 0.5),
        "exp4_maze": (0.3, 1.5, 15.0, 0.5),
    }
    assert set(expected) <= set(builtin_scenarios())
    for scen, (wind_th, sm, hist, interval) in expected.items():
        s = load_scenario(scen)
        assert set(NAMES) <= set(s.algorithms), scen
        params = {n: parse_params(n, s.algorithms[n], where=str(s.path)) for n in NAMES}
        for n in ("surge-cast", "surge-spiral", "particle-filter"):
            assert params[n].gas_threshold == 0.3
            assert params[n].wind_threshold == wind_th
            assert params[n].stop_and_measure_time == sm
        assert params["spiral"].stop_and_measure_time == 10.0
        assert params["spiral"].interval_length == 2.0
        assert params["particle-filter"].wind_history_time == hist
        assert params["particle-filter"].wind_interval == interval
        assert params["particle-filter"].n_estimates == 10
