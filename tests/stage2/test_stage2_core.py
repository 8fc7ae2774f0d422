"""The compiled stage 2 core: a run loads no numba, and Ctrl-C during a parallel call
leaves a complete state."""

import os
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from plumebench.stage2_dispersion import _core, advance
from test_stage2_parallel_writer import _busy_simulation


def test_a_dispersion_run_loads_no_numba(s2, tmp_path):
    # numba's runtime is ~150 MB of every process that runs a kernel; stage 2 runs on its
    # C core, so a run without concentration grids must not import it.
    grid, occ = s2.open_box((20, 10, 6))
    wind = s2.write_wind(tmp_path / "wind.h5", grid, occ, s2.uniform_velocity(grid.shape, (0.5, 0.0, 0.0)))
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        import conftest as s2
        from plumebench.stage2_dispersion.run import run_dispersion
        scen = s2.scenario([dict(position=[0.5, 0.5, 0.3], rate=500.0)],
                           dict(dt=0.1, snapshot_interval=0.5, duration=2.0, eddy_diffusivity=0.01))
        run_dispersion({str(wind)!r}, scen, {str(tmp_path / 'plume.h5')!r}, progress=False, threads=2)
        print("numba" in sys.modules)
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split()[-1] == "False"
    assert (tmp_path / "plume.h5").exists()


def test_ctrl_c_during_a_parallel_call_finishes_the_call_first(monkeypatch):
    # A KeyboardInterrupt raised right after this thread's share of the chunks (where a
    # SIGINT taken during the C call surfaces) must still let the helper threads finish and
    # the gaps be closed: the state is the one of an uninterrupted call.
    monkeypatch.setattr(advance, "PARALLEL_MIN_WORK", 0)
    ref = _busy_simulation(2)
    ref.advance_to_step(4)
    ref.advance(ref.step_index + 3)
    real = _core.lib.pb_move_chunks
    calls = []

    def interrupted_once(*args):
        real(*args)
        main = threading.current_thread() is threading.main_thread()
        calls.append(main)
        if main and calls.count(True) == 1:  # SIGINT reaches only the main thread
            raise KeyboardInterrupt

    sim = _busy_simulation(2)
    sim.advance_to_step(4)
    sim._path_cost = [1.0, 1e-9]  # the parallel path is the faster: it runs
    sim._path_calls = [2, 2]
    monkeypatch.setattr(_core.lib, "pb_move_chunks", interrupted_once)
    with pytest.raises(KeyboardInterrupt):
        sim.advance(sim.step_index + 3)
    assert True in calls and False in calls  # the parallel path ran, with a helper thread
    a, b = ref.get_state(), sim.get_state()
    for key in a:
        assert np.array_equal(a[key], b[key]), key
