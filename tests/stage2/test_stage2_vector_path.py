"""The core's vector paths (four filaments per AVX2 step, eight per AVX-512 step) give the
scalar path's bits, each level this CPU has."""

import os
import subprocess
import sys

import numpy as np
import pytest

from plumebench.formats.windfile import WindData
from plumebench.stage2_dispersion import DispersionConfig, Simulation
from plumebench.stage2_dispersion import advance
from test_stage2_collisions_mass import _reference_room
from test_stage2_parallel_writer import _busy_simulation


def _cpu_flags() -> set[str]:
    if not os.path.exists("/proc/cpuinfo"):
        return set()
    return set(open("/proc/cpuinfo").read().split("flags")[1].split("\n")[0].split())


def _cpu_levels() -> list[str]:
    """The vector paths this CPU has (from /proc/cpuinfo, not from the core's own check)."""
    flags = _cpu_flags()
    levels = ["avx2"] if "avx2" in flags else []
    if {"avx512f", "avx512dq", "avx512vl"} <= flags:
        levels.append("avx512")
    return levels


def _best_level() -> str:
    return (["scalar"] + _cpu_levels())[-1]


@pytest.fixture
def restore_vector_path():
    before = advance.vector_level()
    yield
    advance.vector_path(before)


def _final_states(make, steps, threads=1):
    """The state after ``steps`` calls of one snapshot interval, on the scalar path and on
    each vector path this CPU has (in that order)."""
    out = []
    for level in ["scalar"] + _cpu_levels():
        assert advance.vector_path(level) == level and advance.vector_level() == level
        sim = make()
        sim.threads = threads
        if threads > 1:  # measured costs that make the run-time path choice take the parallel path
            sim._path_cost, sim._path_calls = [1.0, 1e-9], [2, 2]
        for _ in range(steps):
            sim.advance(sim.step_index + sim.steps_per_snapshot)
        out.append(sim.get_state())
    return out


def _assert_same(a, b):
    assert a["step_index"] == b["step_index"]
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype and np.array_equal(a[key], b[key]), key
        else:
            assert a[key] == b[key], key


@pytest.mark.filterwarnings("ignore::plumebench.stage2_dispersion.simulation.CFLWarning")
@pytest.mark.parametrize("release, boundary, interpolation, diffusivity", [
    ("deterministic", "outlet", "trilinear", 0.05),
    ("poisson", "wall", "trilinear", 0.05),
    ("poisson", "wall", "trilinear", 0.0),     # no random walk: the normals are skipped
    ("deterministic", "wall", "nearest", 0.05),  # nearest wind: the scalar path serves both
])
def test_vector_and_scalar_paths_give_the_same_bits(restore_vector_path, release, boundary, interpolation,
                                                    diffusivity):
    # The reference room: two wind frames blended in time, buoyant hydrogen and ethanol,
    # point/sphere/box sources, an obstacle (slow moves), outlets (removals), births inside
    # every call and live counts that are not multiples of 8 (the scalar tail).
    wind, sources = _reference_room()
    disp = DispersionConfig(dt=0.2, snapshot_interval=1.0, duration=4.0, eddy_diffusivity=diffusivity,
                            buoyancy=True, release=release, boundary=boundary, seed=5,
                            space_interpolation=interpolation)
    scalar, *vectors = _final_states(lambda: Simulation(wind, sources, disp), 4)
    for vector in vectors:
        _assert_same(scalar, vector)
    assert len(scalar["uid"]) > 1000 and scalar["removed_count"].sum() > 0


def test_vector_path_is_exact_with_many_filaments_and_two_threads(restore_vector_path, monkeypatch):
    # ~100,000 filaments through an obstacle to an outlet, serial and parallel.
    monkeypatch.setattr(advance, "PARALLEL_MIN_WORK", 0)
    for threads in (1, 2):
        scalar, *vectors = _final_states(lambda: _busy_simulation(threads), 4, threads)
        for vector in vectors:
            _assert_same(scalar, vector)
    assert len(scalar["uid"]) > 10_000


def test_the_environment_sets_the_starting_level():
    code = ("from plumebench.stage2_dispersion import advance; "
            "print(advance.vector_path(), advance.vector_level())")
    best = _best_level()
    expected = {"0": "scalar", "1": "avx2" if "avx2" in _cpu_levels() else "scalar", "2": best, "": best}
    for value, level in expected.items():
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                             env=dict(os.environ, PLUMEBENCH_SIMD=value), cwd="/")
        assert res.returncode == 0, res.stderr[-2000:]
        assert res.stdout.split()[-2:] == [str(level != "scalar"), level]


def test_levels_are_capped_by_the_cpu_and_booleans_still_work(restore_vector_path):
    assert advance.vector_path(False) is False and advance.vector_level() == "scalar"
    assert advance.vector_path(True) is (_best_level() != "scalar") and advance.vector_level() == _best_level()
    assert advance.vector_path("avx512") == _best_level()
    with pytest.raises(ValueError, match="unknown path 'sse9'"):
        advance.vector_path("sse9")


@pytest.mark.filterwarnings("ignore::plumebench.stage2_dispersion.simulation.CFLWarning")  # multi-cell moves
@pytest.mark.parametrize("shape", [(40, 30, 1), (3, 25, 2), (50, 1, 1)])
def test_vector_paths_on_thin_grids(restore_vector_path, shape):
    # Grids one or two cells thick along some axes: the trilinear corners' step is 0 there
    # and every cell is at an edge; an obstacle block and outlets give slow moves and
    # removals; the wind has all three components and two frames.
    from plumebench.formats.grid import Grid, OBSTACLE, OUTLET
    from plumebench.stage2_dispersion import SourceConfig

    grid = Grid((-1.0, 2.0, 0.5), 0.1, shape)
    occ = np.zeros(shape, dtype=np.uint8)
    occ[-1, ...] = OUTLET
    if shape[0] > 10 and shape[1] > 10:
        occ[20:24, 10:14, :] = OBSTACLE
    rng = np.random.default_rng(3)
    vel = rng.normal(0.2, 0.3, (2,) + shape + (3,)).astype(np.float32)
    centre = grid.origin + (np.array(shape) * 0.5 * 0.1)
    sources = [SourceConfig(position=tuple(centre), shape="box", size=tuple(np.array(shape) * 0.05), rate=4000.0)]
    disp = DispersionConfig(dt=0.1, snapshot_interval=0.5, duration=3.0, eddy_diffusivity=0.01, seed=11,
                            release="poisson", boundary="wall")
    wind = WindData(grid, occ, vel, frame_interval=0.7)
    scalar, *vectors = _final_states(lambda: Simulation(wind, sources, disp), 5)
    for vector in vectors:
        _assert_same(scalar, vector)
    assert len(scalar["uid"]) > 100
