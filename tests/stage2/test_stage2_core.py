"""The compiled stage 2 core: a run loads no numba, and Ctrl-C during a parallel call
leaves a complete state."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from plumebench.stage2_dispersion import advance
from test_stage2_parallel_writer import _busy_simulation


def _force_parallel(sim):
    """Measured costs that make the run-time path choice take the parallel path."""
    sim._path_cost, sim._path_calls = [1.0, 1e-9], [2, 2]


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
    # cwd outside the checkout: its plumebench/ folder must not shadow the installed package
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=str(tmp_path))
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split()[-1] == "False"
    assert (tmp_path / "plume.h5").exists()


def test_ctrl_c_during_a_parallel_call_finishes_the_call_first(monkeypatch):
    # SIGINT arrives while the core moves a big population on 2 threads: Python raises
    # KeyboardInterrupt only once the call has returned, so the state is the one of an
    # uninterrupted call (every chunk moved, the gaps closed, the clock written).
    monkeypatch.setattr(advance, "PARALLEL_MIN_WORK", 0)
    states, call_seconds = [], 0.0
    for interrupt in (False, True):
        sim = _busy_simulation(2)
        sim._ensure_capacity(2_000_000)
        sim.advance_to_step(5)
        _force_parallel(sim)
        sim.source_table.rate[:] *= 200  # a long call: ~3 million filament-steps to move
        if interrupt:
            # the signal lands well inside the call (a tenth of its uninterrupted length)
            timer = threading.Timer(call_seconds / 10, os.kill, (os.getpid(), signal.SIGINT))
            timer.start()
            with pytest.raises(KeyboardInterrupt):
                sim.advance(sim.step_index + 5)
                time.sleep(5)  # only if the call had ended before the signal
            timer.join()
        else:
            t0 = time.perf_counter()
            sim.advance(sim.step_index + 5)
            call_seconds = time.perf_counter() - t0
            assert call_seconds > 0.02, call_seconds  # measured 0.14 s
        states.append(sim.get_state())
    assert states[0]["step_index"] == states[1]["step_index"] == 10
    for key in states[0]:
        assert np.array_equal(states[0][key], states[1][key]), key


def _parallel_state_in_child(queue):
    advance.PARALLEL_MIN_WORK = 0
    sim = _busy_simulation(2)
    _force_parallel(sim)
    sim.advance_to_step(10)
    queue.put(sim.get_state())


def test_a_forked_child_starts_its_own_helper_threads(monkeypatch):
    # After a fork the child has none of the parent's helper threads (the study's process
    # pool forks): its first parallel call must start new ones, not wait for the parent's.
    import multiprocessing

    monkeypatch.setattr(advance, "PARALLEL_MIN_WORK", 0)
    parent = _busy_simulation(2)
    _force_parallel(parent)
    parent.advance_to_step(10)  # the parent's helpers are running now
    queue = multiprocessing.get_context("fork").Queue()
    child = multiprocessing.get_context("fork").Process(target=_parallel_state_in_child, args=(queue,))
    child.start()
    state = queue.get(timeout=120)
    child.join(timeout=60)
    assert child.exitcode == 0
    ref = parent.get_state()
    for key in ref:
        assert np.array_equal(ref[key], state[key]), key


def test_without_the_compiled_core_the_cli_says_what_is_missing(tmp_path):
    # Installed without a C compiler (the extension is optional), stage 2 must fail at its
    # first use with one line naming the fix and exit code 2, not a traceback.
    code = textwrap.dedent("""
        import sys
        class NoCore:  # the extension module cannot be found, as when it was not built
            def find_spec(self, name, path=None, target=None):
                if name == "plumebench.stage2_dispersion._filament_core":
                    raise ImportError("no module named _filament_core")
        sys.meta_path.insert(0, NoCore())
        from plumebench.cli import main
        main(sys.argv[1:])
    """)
    res = subprocess.run([sys.executable, "-c", code, "disperse", str(tmp_path / "wind.h5"), "exp3_central_obstacle",
                          "-o", str(tmp_path / "plume.h5"), "--quiet"], capture_output=True, text=True,
                         timeout=300, cwd=str(tmp_path))
    assert res.returncode == 2, res.stderr[-2000:]
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "C compiler" in err[0] and "Traceback" not in res.stderr
    assert not (tmp_path / "plume.h5").exists()
