"""Scenario/table validation: one-line errors that name the file and the key."""

from dataclasses import dataclass
from typing import Literal

import pytest

from plumebench.errors import ConfigError
from plumebench.scenario import load_scenario, parse_scenario_text
from plumebench.schema import parse_table, spec


@dataclass(frozen=True)
class _Demo:
    dt: float = spec(0.1, gt=0)
    n: int = 3
    mode: Literal["a", "b"] = "a"
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    label: str | None = None


def test_parse_table_accepts_valid_values():
    obj = parse_table(_Demo, {"dt": 1, "n": 4, "mode": "b", "point": [1, 2, 3.5]}, "f.toml", "demo")
    assert obj == _Demo(dt=1.0, n=4, mode="b", point=(1.0, 2.0, 3.5))
    assert isinstance(obj.dt, float)


@pytest.mark.parametrize("table, message", [
    ({"dtt": 1}, "f.toml: demo.dtt: unknown key"),
    ({"dt": "fast"}, "f.toml: demo.dt: expected a number"),
    ({"dt": -0.1}, "f.toml: demo.dt: must be > 0"),
    ({"n": 1.5}, "f.toml: demo.n: expected an integer"),
    ({"n": True}, "f.toml: demo.n: expected an integer"),
    ({"mode": "c"}, "f.toml: demo.mode: expected one of 'a', 'b'"),
    ({"point": [1, 2]}, "f.toml: demo.point: expected an array of 3 values"),
    ({"point": [1, "x", 2]}, "f.toml: demo.point[1]: expected a number"),
])
def test_parse_table_errors_name_file_and_key(table, message):
    with pytest.raises(ConfigError) as info:
        parse_table(_Demo, table, "f.toml", "demo")
    assert str(info.value).startswith(message)
    assert "\n" not in str(info.value)


def test_scenario_toml_syntax_error_names_file(tmp_path):
    path = tmp_path / "bad.toml"
    with pytest.raises(ConfigError, match=r"bad.toml: TOML syntax error"):
        parse_scenario_text("[environment\ncell_size = 0.1", path)


def test_scenario_unknown_top_level_key(tmp_path):
    with pytest.raises(ConfigError, match=r"s.toml: wnd: unknown key"):
        parse_scenario_text("[wnd]\n", tmp_path / "s.toml")


def test_scenario_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(ConfigError, match="scenario file not found"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="unknown scenario"):
        load_scenario("no_such_builtin_scenario")
