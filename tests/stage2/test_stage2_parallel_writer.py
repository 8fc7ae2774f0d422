"""Parallel filament update (thread-count independence), the background-compressing plume
writer (direct chunk writes readable by plain HDF5) and the incremental content checksum."""

import json
import os
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from plumebench.formats.checksum import CHECKSUM_ATTR, DatasetDigest, content_checksum, dataset_digest
from plumebench.formats.grid import OBSTACLE, Grid
from plumebench.formats.plumefile import PlumeFile, PlumeWriter, sources_array
from plumebench.formats.windfile import WindData
from plumebench.stage2_dispersion import advance
from plumebench.stage2_dispersion.config import DispersionConfig, SourceConfig
from plumebench.stage2_dispersion.run import run_dispersion
from plumebench.stage2_dispersion.simulation import Simulation

SOURCES = [dict(name="a", position=[1.0, 1.0, 0.5], rate=200.0, gas="ethanol"),
           dict(name="b", position=[1.5, 0.6, 0.5], shape="box", size=[0.4, 0.4, 0.2], rate=100.0,
                gas="methane", c0_ppm=30.0, sigma0=0.05)]
DISP = dict(dt=0.1, snapshot_interval=0.5, warmup=1.0, duration=4.0, eddy_diffusivity=0.02)


@pytest.fixture
def wind(s2, tmp_path):
    grid, occ = s2.open_box((40, 20, 10))
    occ[25:28, 5:15, :] = OBSTACLE
    vel = s2.uniform_velocity(grid.shape, (0.7, 0.1, 0.0), n_frames=2)
    vel[1, ..., 1] = -0.2
    return s2.write_wind(tmp_path / "wind.h5", grid, occ, vel, frame_interval=2.0)



_CHILD = textwrap.dedent("""
    import sys, numba
    from plumebench.stage2_dispersion.run import run_dispersion
    sys.path.insert(0, sys.argv[4])
    import conftest as s2
    import test_stage2_parallel_writer as t
    run_dispersion(sys.argv[1], s2.scenario(t.SOURCES, t.DISP), sys.argv[2], seed=11, progress=False)
    print(numba.get_num_threads())
""")


def test_dataset_does_not_depend_on_the_number_of_threads(s2, tmp_path, wind):
    here = os.path.dirname(__file__)
    outs = []
    for threads in ("1", "2"):
        out = tmp_path / f"p{threads}.h5"
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        res = subprocess.run([sys.executable, "-c", _CHILD, str(wind), str(out), threads, here], env=env,
                             cwd=str(tmp_path), capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr[-2000:]
        assert res.stdout.split()[-1] == threads  # the child really ran with that many threads
        outs.append(out)
    a, b = s2.read_datasets(outs[0])[0], s2.read_datasets(outs[1])[0]
    assert sorted(a) == sorted(b) and a["snapshots/filaments"].shape[0] > 1000
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), key


def _busy_simulation(threads):
    grid = Grid((0.0, 0.0, 0.0), 0.1, (30, 20, 10))
    occ = np.zeros(grid.shape, dtype=np.uint8)
    occ[-3:, :, :] = 2  # outlet: many removals, so compaction across chunks is exercised
    occ[10:12, 5:15, :] = OBSTACLE
    vel = np.zeros((1,) + grid.shape + (3,), dtype=np.float32)
    vel[..., 0], vel[..., 1] = 1.5, 0.2
    sources = [SourceConfig(position=(0.5, 1.0, 0.5), shape="box", size=(0.8, 1.8, 0.8), rate=20000.0),
               SourceConfig(position=(1.5, 0.5, 0.5), rate=3000.0)]
    disp = DispersionConfig(dt=0.05, snapshot_interval=0.25, duration=1.0, eddy_diffusivity=0.02,
                            release="poisson", seed=9)
    return Simulation(WindData(grid, occ, vel), sources, disp, threads=threads)


def test_serial_parallel_chunking_and_call_splits_give_the_same_state(monkeypatch):
    # The streams are addressed by (step, filament id): the serial path, the parallel one
    # with any number of chunks, and any split of the steps into calls give one result.
    states = []
    for threads, min_work, split in ((1, 0, 5), (2, 0, 5), (2, 0, 1), (2, 10 ** 9, 3)):
        monkeypatch.setattr(advance, "PARALLEL_MIN_WORK", min_work)
        sim = _busy_simulation(threads)
        for target in range(split, 25, split):
            sim.advance_to_step(target)
        sim.advance_to_step(25)
        states.append(sim.get_state())
    ref = states[0]
    assert len(ref["pos"]) > 3000 and ref["removed_count"].sum() > 3000
    assert np.all(np.diff(ref["uid"]) > 0)  # release order kept through the compaction
    for other in states[1:]:
        for key in ref:
            assert np.array_equal(ref[key], other[key]), key


def _writer(path, chunk_rows, compression="gzip"):
    grid = Grid((0.0, 0.0, 0.0), 0.1, (4, 3, 2))
    occ = np.zeros(grid.shape, dtype=np.uint8)
    vel = np.zeros((1,) + grid.shape + (3,), dtype=np.float32)
    src = sources_array([dict(name="s", gas="methane", position=(0.1, 0.1, 0.1), rate=1.0)])
    return PlumeWriter(path, grid, occ, vel, 1.0, None, src, ["methane"], {"seed": 1}, compression=compression,
                       chunk_rows=chunk_rows)


@pytest.mark.parametrize("compression", ["gzip", "none"])
def test_writer_direct_chunks_read_back_with_plain_hdf5(tmp_path, compression):
    rng = np.random.default_rng(0)
    snaps = [rng.random((int(k), 5)).astype(np.float32) for k in rng.integers(0, 150, 40)]
    w = _writer(tmp_path / "p.h5", chunk_rows=64, compression=compression)
    assert w._direct == (compression == "gzip")
    for i, fil in enumerate(snaps):
        w.append(0.5 * i, fil, np.array([i]), np.array([0.0]))
        if i in (7, 20):  # checkpoint flushes in the middle of a chunk, later overwritten
            w.flush()
    w.finish()
    with h5py.File(tmp_path / "p.h5", "r") as fh:
        ds = fh["snapshots/filaments"]
        assert ds.chunks == (64, 1) and ds.shuffle == (compression == "gzip")
        assert ds.compression == ("gzip" if compression == "gzip" else None)
        np.testing.assert_array_equal(ds[...], np.concatenate(snaps))
        np.testing.assert_array_equal(fh["snapshots/offsets"][...], np.cumsum([0] + [len(s) for s in snaps]))
        np.testing.assert_array_equal(fh["snapshots/time"][...], 0.5 * np.arange(40))
        np.testing.assert_array_equal(fh["snapshots/released"][:, 0], np.arange(40))
        # the stamped checksum (from running digests) equals a full recomputation
        assert fh.attrs[CHECKSUM_ATTR] == content_checksum(fh)
    with PlumeFile.open(tmp_path / "p.h5") as pf:
        np.testing.assert_array_equal(pf.snapshot(33), snaps[33])


def test_writer_resumes_and_keeps_digests(tmp_path):
    rng = np.random.default_rng(1)
    snaps = [rng.random((int(k), 5)).astype(np.float32) for k in rng.integers(1, 90, 30)]
    w = _writer(tmp_path / "a.h5", 64)
    for i, fil in enumerate(snaps):
        w.append(float(i), fil)
    w.finish()
    w = _writer(tmp_path / "b.h5", 64)
    for i, fil in enumerate(snaps[:17]):
        w.append(float(i), fil)
    w.flush()
    w.append(99.0, snaps[0])  # written after the checkpoint: cut off by the reopen
    w.close()
    w = PlumeWriter.reopen(tmp_path / "b.h5", 17)
    for i, fil in enumerate(snaps[17:], start=17):
        w.append(float(i), fil)
    w.finish()
    with h5py.File(tmp_path / "a.h5", "r") as fa, h5py.File(tmp_path / "b.h5", "r") as fb:
        np.testing.assert_array_equal(fa["snapshots/filaments"][...], fb["snapshots/filaments"][...])
        assert fb.attrs[CHECKSUM_ATTR] == content_checksum(fb) == fa.attrs[CHECKSUM_ATTR]


def test_checksum_is_over_per_dataset_digests(tmp_path):
    path = tmp_path / "c.h5"
    data = np.arange(12, dtype=">f4").reshape(4, 3)  # big-endian on disk: hashed little-endian
    with h5py.File(path, "w") as fh:
        fh.attrs["format"] = "x"
        fh.create_dataset("g/d", data=data, chunks=(2, 3), compression="gzip")
        value = content_checksum(fh)
        assert dataset_digest(fh["g/d"]) == DatasetDigest.of_dataset(fh["g/d"]).digest()
        running = DatasetDigest()
        running.update(data[:1].astype("<f4"))
        running.update(data[1:])
        assert running.digest() == dataset_digest(fh["g/d"])
        assert content_checksum(fh, {"g/d": running.digest()}) == value
        assert content_checksum(fh, {"g/d": DatasetDigest().digest()}) != value  # the digest is used
        fh["g/d"][2, 1] = 7.5
        assert content_checksum(fh) != value


def test_resume_gives_identical_data_with_stream_keys(s2, tmp_path, wind, stop_after_snapshots):
    scen = s2.scenario(SOURCES, DISP)
    full = run_dispersion(wind, scen, tmp_path / "full.h5", seed=2, progress=False)
    out = tmp_path / "cut.h5"
    stop_after_snapshots(3)
    with pytest.raises(KeyboardInterrupt):
        run_dispersion(wind, scen, out, seed=2, progress=False)
    stop_after_snapshots(None)
    with h5py.File(out.with_name(out.name + ".checkpoint"), "r") as fh:
        state = json.loads(fh.attrs["rng_state"])  # the whole random state: three stream keys
        assert len(state["splitmix64_keys"]) == 3
    run_dispersion(wind, scen, out, seed=2, progress=False, resume=True)
    a, b = s2.read_datasets(full)[0], s2.read_datasets(out)[0]
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), key



def test_the_faster_path_is_chosen_and_the_slower_one_probed(monkeypatch):
    # Serial and parallel give the same bits, so the run takes whichever measured faster
    # (on a busy machine the parallel path can lose), retrying the other now and then.
    monkeypatch.setattr(advance, "PARALLEL_MIN_WORK", 0)
    used = []
    real = advance.Engine.run
    monkeypatch.setattr(advance.Engine, "run", lambda self, n, steps, threads=1: used.append(
        "advance_parallel" if threads > 1 else "advance_serial") or real(self, n, steps, threads))
    sim = _busy_simulation(2)
    sim.advance_to_step(2)  # filaments released: every call from now on may go parallel
    sim._ensure_capacity(100_000)  # no call repeated for want of room
    sim._path_cost = [1e-9, None]
    used.clear()
    sim.advance(sim.step_index + 1)
    # an unmeasured path is tried; its first call (kernel loading, thread start) is not counted
    assert used == ["advance_parallel"] and sim._path_cost[1] is None
    sim.advance(sim.step_index + 1)
    assert used == ["advance_parallel"] * 2 and sim._path_cost[1] is not None
    for costs, usual in (([1e-9, 1e-6], "advance_serial"), ([1e-6, 1e-9], "advance_parallel")):
        used.clear()
        monkeypatch.setattr(sim, "_record_cost", lambda parallel, cost: None)  # keep the preset costs
        sim._path_cost = costs
        calls = 2 * sim._PROBE_EVERY
        for k in range(calls):
            sim.advance(sim.step_index + 1)
        probes = 2 * sim._PROBE_CALLS  # two probes of _PROBE_CALLS calls each
        assert used.count(usual) == calls - probes and len(used) == calls


def test_one_slow_call_does_not_switch_the_path_but_a_slower_path_does():
    # A call slowed by another process (3x and more on a busy 2-vCPU machine) must not send
    # the run to the slower path; calls that stay slow must (the cost is the mean of the
    # last calls without the slowest one).
    sim = _busy_simulation(2)
    for path, cost in ((0, 2e-9), (1, 1e-9)):
        for _ in range(sim._COST_SAMPLES + 1):  # the first call after a switch is not counted
            sim._record_cost(bool(path), cost)
    sim._eligible_calls = 10  # not a probe
    assert sim._path_cost == [2e-9, 1e-9] and sim._choose_parallel()
    sim._record_cost(True, 20e-9)  # one outlier: dropped
    assert sim._path_cost[1] == 1e-9 and sim._choose_parallel()
    sim._record_cost(True, 20e-9)  # slow twice: counted
    assert sim._path_cost[1] * sim._SERIAL_MARGIN > 2e-9 and not sim._choose_parallel()


def test_the_first_call_after_a_switch_is_not_counted():
    # It pays for waking the sleeping helper threads; a probe is therefore two calls.
    sim = _busy_simulation(2)
    sim._record_cost(False, 1e-9)
    sim._record_cost(False, 1e-9)
    sim._record_cost(True, 50e-9)  # the switch: not counted
    assert sim._path_cost == [1e-9, None]
    sim._record_cost(True, 3e-9)
    assert sim._path_cost == [1e-9, 3e-9]
    sim._record_cost(False, 40e-9)  # back: not counted either
    assert sim._path_cost == [1e-9, 3e-9]


def test_writing_time_counts_in_the_cost_of_the_path_that_preceded_it(monkeypatch):
    # With writing, two update threads slow the background compression down; the path
    # choice weighs the whole snapshot interval, so the writing time after a call is
    # charged to the path that call took.
    monkeypatch.setattr(advance, "PARALLEL_MIN_WORK", 0)
    sim = _busy_simulation(2)
    sim.advance_to_step(2)
    sim._ensure_capacity(100_000)
    sim._path_cost = [1e-6, None]  # serial measured slow: the parallel path is tried
    for _ in range(3):
        sim.advance(sim.step_index + 1)
    before, work = sim._path_cost[1], sim._last_work
    assert sim._last_path == 1 and work > 0 and before is not None
    assert len(sim._path_samples[1]) == 2  # the first call of the path is not counted
    sim.charge_to_last_call(work * 1e-6)  # 1 us per filament-step of writing after it
    assert sim._path_cost[1] == pytest.approx(before + 1e-6)  # + the mean writing time after its calls
    charged = sim._path_cost[1]
    serial = 0.9 * sim._SERIAL_MARGIN * charged  # between the two parallel costs
    sim._eligible_calls = 10  # not probes
    sim._path_cost = [serial, before]
    assert sim._choose_parallel()  # the call alone: parallel
    sim._path_cost = [serial, charged]
    assert not sim._choose_parallel()  # with its writing: serial
