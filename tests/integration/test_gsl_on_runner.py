"""The GSL algorithms on the real stage 1-2-3 chain (issue 5's runner-based points).

- Surge-Cast finds the source in a uniform-wind empty room in at least 9 of 10 seeded trials.
- Every algorithm completes trials in the central-obstacle scenario without errors.
"""

import dataclasses
from pathlib import Path

import pytest

from plumebench.algorithms.interface import available
from plumebench.scenario import load_scenario
from plumebench.stage1_wind.build import build_wind_file
from plumebench.stage2_dispersion.run import run_dispersion
from plumebench.stage3_player.player import Player
from plumebench.stage3_player.runner import run_trial

HERE = Path(__file__).parent
STUDY_ALGORITHMS = ("surge-cast", "spiral", "surge-spiral", "particle-filter")


def _plume(scenario, folder: Path, duration=None) -> Path:
    wind = folder / "wind.h5"
    plume = folder / "plume.h5"
    build_wind_file(scenario, wind)
    run_dispersion(wind, scenario, plume, seed=0, duration=duration, progress=False)
    return plume


def test_surge_cast_finds_source_in_uniform_wind_empty_room(tmp_path):
    scenario = load_scenario(HERE / "empty_room_uniform.toml")
    plume = _plume(scenario, tmp_path)
    with Player(plume) as player:
        rows = [run_trial(scenario, player, "surge-cast", seed=seed, trial_index=seed).to_row()
                for seed in range(10)]
    assert all(not r["error"] for r in rows), [r["error"] for r in rows]
    successes = sum(r["success"] for r in rows)
    assert successes >= 9, [(r["stop_reason"], r["time"]) for r in rows]
    # Success means the robot really ended within the success radius of the source.
    for r in rows:
        if r["success"]:
            x, y = r["path"][-1][1:3]
            assert ((x - 1.5) ** 2 + (y - 3.0) ** 2) ** 0.5 <= scenario.trial.success_radius + 0.05


@pytest.mark.slow
def test_every_algorithm_completes_trials_in_central_obstacle_room(tmp_path):
    assert set(STUDY_ALGORITHMS) <= set(available())
    scenario = load_scenario("exp3_central_obstacle")
    # A shorter plume and time limit keep the test quick; the trial loops the stationary window.
    scenario = scenario.replace(trial=dataclasses.replace(scenario.trial, timeout=120.0))
    plume = _plume(scenario, tmp_path, duration=60.0)
    with Player(plume) as player:
        for algorithm in STUDY_ALGORITHMS:
            for seed in (0, 1):
                row = run_trial(scenario, player, algorithm, seed=seed, trial_index=seed).to_row()
                assert row["error"] == "", (algorithm, row["error"])
                assert row["stop_reason"] in {"source_reached", "timeout", "declared", "algorithm_done"}
                assert row["time"] <= 120.0 + 1e-9
                assert row["distance"] > 0.0, (algorithm, row)
