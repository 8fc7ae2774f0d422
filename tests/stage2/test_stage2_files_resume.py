"""plume.h5 contents, determinism, resume after an interruption, and bad input."""

import h5py
import numpy as np
import pytest

from plumebench.cli import main
from plumebench.errors import PlumebenchError
from plumebench.scenario import load_scenario
from plumebench.formats.grid import OBSTACLE
from plumebench.formats import plumefile
from plumebench.formats.plumefile import PlumeFile
from plumebench.stage2_dispersion.run import checkpoint_path, partial_path, run_dispersion

SOURCES = [dict(name="a", position=[1.0, 1.0, 0.5], rate=40.0, gas="ethanol"),
           dict(name="b", position=[1.5, 0.6, 0.5], shape="box", size=[0.4, 0.4, 0.2], rate=20.0,
                gas="Methane", c0_ppm=30.0, sigma0=0.05)]
DISP = dict(dt=0.1, snapshot_interval=0.5, warmup=2.0, duration=6.0, eddy_diffusivity=0.01)


@pytest.fixture
def wind(s2, tmp_path):
    grid, occ = s2.open_box((40, 20, 10))
    occ[25:28, 5:15, :] = OBSTACLE
    vel = s2.uniform_velocity(grid.shape, (0.7, 0.1, 0.0), n_frames=3)
    vel[1] *= 0.5
    vel[2, ..., 1] = -0.2
    return s2.write_wind(tmp_path / "wind.h5", grid, occ, vel, frame_interval=2.0, loop=(1, 2))


def test_file_layout_and_contents(s2, tmp_path, wind):
    disp = dict(DISP, concentration_grid="slice", slice_height=0.5)
    out = run_dispersion(wind, s2.scenario(SOURCES, disp), tmp_path / "p.h5", seed=5, progress=False)
    assert not partial_path(out).exists() and not checkpoint_path(out).exists()
    with PlumeFile.open(out) as pf:
        assert pf.attrs["complete"] == 1 and pf.attrs["seed"] == 5
        assert pf.gases == ["ethanol", "methane"]
        assert list(pf.source_table("gas")) == ["ethanol", "methane"]
        assert list(pf.sources["gas_index"]) == [0, 1]
        np.testing.assert_allclose(pf.times, 2.0 + 0.5 * np.arange(13))
        assert pf.stationary_window == (2.0, 8.0)
        assert pf.parameters["seed"] == 5 and pf.parameters["dt"] == 0.1 and pf.parameters["duration"] == 6.0
        assert pf.parameters["sources"][1]["gas"] == "methane"
        assert pf.wind_loop == (1, 2) and pf.wind_velocity.shape[0] == 3
        assert len(pf.attrs["wind_sha256"]) == 64
        conc = pf.fh["concentration"]
        assert conc.shape == (13, 2, 40, 20) and conc.attrs["height"] == 0.5
        assert conc[-1].max() > 0
        fil = pf.snapshot(12)
        assert fil.dtype == np.float32 and fil.shape[1] == 5 and set(np.unique(fil[:, 4])) == {0.0, 1.0}
        ds = pf.fh["snapshots/filaments"]
        assert ds.compression == "gzip" and ds.shuffle


def test_same_seed_identical_different_seed_differs(s2, tmp_path, wind):
    sc = s2.scenario(SOURCES, DISP)
    a = run_dispersion(wind, sc, tmp_path / "a.h5", seed=1, progress=False)
    b = run_dispersion(wind, sc, tmp_path / "b.h5", seed=1, progress=False)
    c = run_dispersion(wind, sc, tmp_path / "c.h5", seed=2, progress=False)
    s2.assert_same_data(a, b)
    with PlumeFile.open(a) as pa, PlumeFile.open(c) as pc:
        assert not np.array_equal(pa.snapshot(10), pc.snapshot(10)) or len(pa.snapshot(10)) != len(pc.snapshot(10))


@pytest.mark.parametrize("k", [1, 5])
def test_resume_after_interruption_gives_identical_data(s2, tmp_path, wind, k, stop_after_snapshots):
    sc = s2.scenario(SOURCES, dict(DISP, release="poisson"))
    ref = run_dispersion(wind, sc, tmp_path / "ref.h5", seed=9, progress=False)
    out = tmp_path / "int.h5"
    out.write_bytes(b"previous complete file")
    stop_after_snapshots(k)
    with pytest.raises(KeyboardInterrupt):
        run_dispersion(wind, sc, out, seed=9, progress=False, force=True)
    stop_after_snapshots(None)
    # Ctrl-C leaves the previous file untouched plus a resumable checkpoint
    assert out.read_bytes() == b"previous complete file"
    assert checkpoint_path(out).exists() and partial_path(out).exists()
    with pytest.raises(PlumebenchError, match="made with other inputs"):
        run_dispersion(wind, sc, out, seed=10, progress=False, force=True, resume=True)
    run_dispersion(wind, sc, out, seed=9, progress=False, force=True, resume=True)
    assert not checkpoint_path(out).exists() and not partial_path(out).exists()
    s2.assert_same_data(ref, out)


def test_resume_twice_and_via_cli(s2, tmp_path, wind, stop_after_snapshots):
    toml = s2.scenario_toml(tmp_path / "sc.toml", SOURCES, DISP)
    config = load_scenario(toml).stage2
    ref = run_dispersion(wind, config, tmp_path / "ref.h5", progress=False)
    out = tmp_path / "p.h5"
    for k in (3, 7):
        stop_after_snapshots(k)
        with pytest.raises(KeyboardInterrupt):
            run_dispersion(wind, config, out, progress=False, resume=k == 7)
    stop_after_snapshots(None)
    with pytest.raises(SystemExit) as exc:
        main(["disperse", str(wind), str(toml), "-o", str(out), "--resume", "--quiet"])
    assert exc.value.code == 0
    s2.assert_same_data(ref, out)


def _cli(args):
    with pytest.raises(SystemExit) as exc:
        main(args)
    return exc.value.code


def _no_outputs(tmp_path, name="out.h5"):
    return [p.name for p in tmp_path.iterdir() if p.name.startswith(name) or p.name.startswith("." + name)]


@pytest.mark.parametrize("problem, message", [
    (dict(sources=[dict(position=[9.0, 1.0, 0.5])]), "outside the grid"),
    (dict(sources=[dict(position=[2.6, 1.0, 0.5])]), "inside a solid cell"),
    (dict(sources=[dict(position=[1.0, 1.0, 0.5], gas="unobtainium")]), "unknown gas 'unobtainium'"),
    (dict(sources=[dict(position=[1.0, 1.0, 0.5], rate=0.0)]), "rate: must be > 0"),
    (dict(sources=[dict(position=[1.0, 1.0, 0.5], rate=-3.0)]), "rate: must be > 0"),
    (dict(dispersion=dict(DISP, duration=0.0)), "duration: must be > 0"),
    (dict(dispersion=dict(DISP, snapshot_interval=0.25)), "whole number of steps"),
])
def test_bad_scenario_values_exit_2_without_output(s2, tmp_path, wind, capsys, problem, message):
    toml = s2.scenario_toml(tmp_path / "bad.toml", problem.get("sources", SOURCES), problem.get("dispersion", DISP))
    assert _cli(["disperse", str(wind), str(toml), "-o", str(tmp_path / "out.h5"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and message in err and "\n" not in err
    assert _no_outputs(tmp_path) == []


def test_bad_duration_option_and_unwritable_output(s2, tmp_path, wind, capsys):
    toml = s2.scenario_toml(tmp_path / "sc.toml", SOURCES, DISP)
    assert _cli(["disperse", str(wind), str(toml), "-o", str(tmp_path / "out.h5"), "--duration", "-1"]) == 2
    assert "duration: must be > 0" in capsys.readouterr().err
    assert _cli(["disperse", str(wind), str(toml), "-o", str(tmp_path / "nodir" / "out.h5")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "out.h5").write_bytes(b"x")
    assert _cli(["disperse", str(wind), str(toml), "-o", str(tmp_path / "out.h5")]) == 2
    assert "exists" in capsys.readouterr().err
    assert (tmp_path / "out.h5").read_bytes() == b"x"


def test_bad_wind_files(s2, tmp_path, capsys):
    toml = s2.scenario_toml(tmp_path / "sc.toml", SOURCES, DISP)
    out = str(tmp_path / "out.h5")
    assert _cli(["disperse", str(tmp_path / "missing.h5"), str(toml), "-o", out]) == 2
    assert "file not found" in capsys.readouterr().err
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as fh:
        fh["x"] = 1
    assert _cli(["disperse", str(foreign), str(toml), "-o", out]) == 2
    assert "not a plumebench file" in capsys.readouterr().err
    grid, occ = s2.open_box((40, 20, 10))
    newer = s2.write_wind(tmp_path / "newer.h5", grid, occ, s2.uniform_velocity(grid.shape))
    with h5py.File(newer, "a") as fh:
        fh.attrs["format_version"] = 99
    assert _cli(["disperse", str(newer), str(toml), "-o", out]) == 2
    assert "format_version 99" in capsys.readouterr().err
    assert _no_outputs(tmp_path) == []


def test_write_failing_midway_leaves_no_output(s2, tmp_path, wind, monkeypatch, capsys):
    toml = s2.scenario_toml(tmp_path / "sc.toml", SOURCES, DISP)
    out = tmp_path / "out.h5"
    original = plumefile.PlumeWriter.append

    def failing(self, *args, **kwargs):
        if self.n_snapshots == 3:
            raise OSError(28, "No space left on device")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(plumefile.PlumeWriter, "append", failing)
    assert _cli(["disperse", str(wind), str(toml), "-o", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "write failed" in err and "No space left" in err
    assert _no_outputs(tmp_path) == []


def test_zstd_compression_roundtrip(s2, tmp_path, wind):
    pytest.importorskip("hdf5plugin")
    sc = s2.scenario(SOURCES, DISP)
    a = run_dispersion(wind, sc, tmp_path / "g.h5", progress=False)
    b = run_dispersion(wind, sc, tmp_path / "z.h5", progress=False, compression="zstd")
    with PlumeFile.open(a) as pa, PlumeFile.open(b) as pb:
        for i in range(pa.n_snapshots):
            np.testing.assert_array_equal(pa.snapshot(i), pb.snapshot(i))


def test_ctrl_c_between_snapshots_checkpoints_the_current_step(s2, tmp_path, wind, monkeypatch):
    # The state is whole between two compiled calls, so Ctrl-C between snapshots 5 (step
    # 45) and 6 (step 50) checkpoints step 47 and the resumed run gives the same data.
    from plumebench.stage2_dispersion.simulation import Simulation

    sc = s2.scenario(SOURCES, DISP)
    ref = run_dispersion(wind, sc, tmp_path / "ref.h5", progress=False)
    out = tmp_path / "p.h5"
    original = Simulation.advance

    def interrupted(self, target):
        if self.step_index == 47:
            raise KeyboardInterrupt
        original(self, min(target, self.step_index + 1))  # one step per call

    monkeypatch.setattr(Simulation, "advance", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_dispersion(wind, sc, out, progress=False)
    monkeypatch.setattr(Simulation, "advance", original)
    assert not out.exists() and checkpoint_path(out).exists()
    with h5py.File(checkpoint_path(out), "r") as fh:
        assert fh.attrs["n_snapshots"] == 6 and fh.attrs["step_index"] == 47
    run_dispersion(wind, sc, out, progress=False, resume=True)
    s2.assert_same_data(ref, out)


def test_concentration_volume_matches_kernel(s2, tmp_path, wind):
    from plumebench.stage2_dispersion.concentration import concentration_on_grid

    disp = dict(DISP, concentration_grid="volume", cutoff_sigmas=4.0)
    out = run_dispersion(wind, s2.scenario(SOURCES, disp), tmp_path / "v.h5", progress=False)
    with PlumeFile.open(out) as pf:
        conc = pf.fh["concentration"]
        assert conc.shape == (13, 2) + pf.grid.shape and conc.chunks == (1, 2) + pf.grid.shape
        expected = concentration_on_grid(pf.snapshot(7), pf.sources["c0_ppm"], pf.sources["sigma0"], pf.grid,
                                         cutoff_sigmas=4.0, source_gas=pf.sources["gas_index"],
                                         occupancy=pf.occupancy)
        np.testing.assert_array_equal(conc[7], expected)
        assert np.all(conc[7][:, pf.occupancy == OBSTACLE] == 0) and conc[7].max() > 0


def test_cfl_warning_is_one_line_on_stderr(s2, tmp_path, capsys):
    grid, occ = s2.open_box((40, 20, 10))
    fast = s2.write_wind(tmp_path / "fast.h5", grid, occ, s2.uniform_velocity(grid.shape, (3.0, 0.0, 0.0)))
    toml = s2.scenario_toml(tmp_path / "sc.toml", SOURCES[:1], dict(DISP, duration=1.0))
    assert _cli(["disperse", str(fast), str(toml), "-o", str(tmp_path / "p.h5"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "warning: " in err and "exceeds the cell size 0.1 m (CFL > 1)" in err


def test_threads_option_changes_only_the_speed(s2, tmp_path, wind, capsys, monkeypatch):
    from plumebench.stage2_dispersion import advance

    monkeypatch.setattr(advance, "PARALLEL_MIN_WORK", 0)  # the 2-thread run really goes parallel
    toml = s2.scenario_toml(tmp_path / "sc.toml", SOURCES, DISP)
    outs = [tmp_path / f"t{n}.h5" for n in (1, 2)]
    for n, out in zip((1, 2), outs):
        assert _cli(["disperse", str(wind), str(toml), "-o", str(out), "--quiet", "--threads", str(n)]) == 0
    s2.assert_same_data(*outs)
    assert _cli(["disperse", str(wind), str(toml), "-o", str(tmp_path / "t0.h5"), "--threads", "0"]) == 2
    assert "--threads" in capsys.readouterr().err and not (tmp_path / "t0.h5").exists()
