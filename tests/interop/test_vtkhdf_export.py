"""``export-vtk``: wind.h5 / plume.h5 -> temporal VTKHDF ImageData, read back with VTK's own
reader (vtkHDFReader): values, spacing, origin, time steps."""

from __future__ import annotations

import numpy as np
import pytest

from plumebench.cli import main
from plumebench.interop.vtkhdf import VTKHDFImage, export_vtkhdf
from plumebench.stage2_dispersion.concentration import concentration_on_grid
from plumebench.formats.grid import OBSTACLE

import bridge_data as bd

vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402


def _read_vtk(path):
    """(reader, times) with VTK's reader; times from the pipeline's TIME_STEPS key."""
    reader = vtk.vtkHDFReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    info = reader.GetOutputInformation(0)
    key = vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS()
    times = [info.Get(key, i) for i in range(info.Length(key))]
    return reader, times


def _cells(reader, step, name):
    reader.SetStep(step)
    reader.Update()
    image = reader.GetOutput()
    arr = image.GetCellData().GetArray(name)
    assert arr is not None, f"no cell array {name!r}"
    return image, vtk_to_numpy(arr)


def _ours_flat(volume):
    """(nx, ny, nz[, c]) -> VTK's flat cell order (x fastest)."""
    axes = (2, 1, 0) + tuple(range(3, volume.ndim))
    return np.transpose(volume, axes).reshape((-1,) + volume.shape[3:])


def test_wind_file_every_frame_as_time_steps(tmp_path):
    wind = bd.write_wind(tmp_path / "wind.h5", n_frames=3)
    res = export_vtkhdf(wind, tmp_path / "wind.vtkhdf")
    assert res["steps"] == 3 and res["kind"] == "wind"
    reader, times = _read_vtk(tmp_path / "wind.vtkhdf")
    assert reader.GetNumberOfSteps() == 3
    np.testing.assert_allclose(times, [0.0, 2.0, 4.0])
    vel = bd.velocity(3)
    for f in range(3):
        image, got = _cells(reader, f, "velocity")
        assert image.GetDimensions() == tuple(n + 1 for n in bd.GRID.shape)     # points = cells + 1
        assert image.GetNumberOfCells() == bd.GRID.n_cells
        np.testing.assert_allclose(image.GetSpacing(), (0.25, 0.25, 0.25))
        np.testing.assert_allclose(image.GetOrigin(), bd.GRID.origin)
        np.testing.assert_array_equal(got, _ours_flat(vel[f]))
        _, occ = _cells(reader, f, "occupancy")
        np.testing.assert_array_equal(occ, _ours_flat(bd.occupancy()))
    # one probe by coordinates: the cell containing (0.9, 1.1, 0.6) in frame 2
    image, got = _cells(reader, 2, "velocity")
    ijk, pcoords = [0, 0, 0], [0.0, 0.0, 0.0]
    assert image.ComputeStructuredCoordinates((0.9, 1.1, 0.6), ijk, pcoords) == 1
    cell = image.ComputeCellId(ijk)
    i, j, k = bd.GRID.cell_index(np.array([0.9, 1.1, 0.6]))
    assert tuple(ijk) == (i, j, k)
    np.testing.assert_allclose(got[cell], [1.0 + 2 + 0.1 * i, 0.01 * j - 0.4, 0.001 * k], rtol=1e-6)


def test_plume_file_concentration_per_snapshot_and_wind_in_force(tmp_path):
    plume = bd.write_plume(tmp_path / "plume.h5")
    out = tmp_path / "plume.vtkhdf"
    res = export_vtkhdf(plume, out, progress=False, kernel=concentration_on_grid)
    assert res["arrays"] == ["occupancy", "velocity", "concentration", "concentration_ethanol",
                             "concentration_methane"]
    reader, times = _read_vtk(out)
    np.testing.assert_allclose(times, [0.0, 1.5, 3.0, 4.5])
    centres = bd.GRID.centers().reshape(-1, 3)
    solid = (bd.occupancy() == OBSTACLE).ravel()
    vel = bd.velocity(3)
    for step, (t, fil) in enumerate(zip(times, bd.snapshots(4))):
        _, conc = _cells(reader, step, "concentration")
        ref = bd.concentration_reference(fil, centres)
        ref[solid] = 0.0
        assert ref.max() > 1.0                            # the test sees real plume values
        ref_vtk = _ours_flat(ref.reshape(bd.GRID.shape))
        np.testing.assert_allclose(conc, ref_vtk, rtol=1e-5, atol=1e-6)
        _, eth = _cells(reader, step, "concentration_ethanol")
        _, met = _cells(reader, step, "concentration_methane")
        np.testing.assert_allclose(eth + met, conc, rtol=1e-6, atol=1e-6)
        only_eth = fil[fil[:, 4] == 0]
        ref_eth = bd.concentration_reference(only_eth, centres)
        ref_eth[solid] = 0.0
        np.testing.assert_allclose(eth, _ours_flat(ref_eth.reshape(bd.GRID.shape)), rtol=1e-5, atol=1e-6)
        # the wind shown is the frame in force at t (floor(t / 2 s), last frame held)
        _, w = _cells(reader, step, "velocity")
        np.testing.assert_array_equal(w, _ours_flat(vel[min(int(t // 2.0), 2)]))


def test_stride_and_our_reader_agree_with_vtk(tmp_path):
    plume = bd.write_plume(tmp_path / "plume.h5")
    out = tmp_path / "s.vtkhdf"
    export_vtkhdf(plume, out, stride=2, progress=False, kernel=concentration_on_grid)
    reader, times = _read_vtk(out)
    np.testing.assert_allclose(times, [0.0, 3.0])
    with VTKHDFImage.open(out) as img:
        np.testing.assert_allclose(img.times, times)
        assert img.shape == bd.GRID.shape
        np.testing.assert_allclose(img.origin, bd.GRID.origin)
        for step in range(2):
            for name in ("velocity", "concentration", "occupancy"):
                _, ref = _cells(reader, step, name)
                np.testing.assert_array_equal(_ours_flat(img.cell_array(name, step)), ref)


def test_cli_export_vtk_atomic_no_overwrite_and_bad_input(tmp_path, capsys):
    wind = bd.write_wind(tmp_path / "wind.h5")
    out = tmp_path / "w.vtkhdf"
    with pytest.raises(SystemExit) as ex:
        main(["export-vtk", str(wind), "-o", str(out)])
    assert ex.value.code == 0
    assert "3 time steps" in capsys.readouterr().out
    before = out.read_bytes()
    with pytest.raises(SystemExit) as ex:
        main(["export-vtk", str(wind), "-o", str(out)])
    assert ex.value.code == 2 and "use --force" in capsys.readouterr().err
    assert out.read_bytes() == before
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(SystemExit) as ex:
        main(["export-vtk", str(tmp_path / "junk.h5"), "-o", str(tmp_path / "j.vtkhdf")])
    err = capsys.readouterr().err
    assert ex.value.code == 2 and err.startswith("error: ") and "junk.h5" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "j.vtkhdf").exists()
    assert not list(tmp_path.glob(".*partial*"))


def test_cli_progress_line_names_the_unit(tmp_path, capsys):
    plume = bd.write_plume(tmp_path / "plume.h5")
    with pytest.raises(SystemExit):
        main(["export-vtk", str(plume), "-o", str(tmp_path / "p.vtkhdf")])
    err = capsys.readouterr().err
    assert "export-vtk 100%" in err and "4/4 snapshots" in err


def test_docs_render_script_draws_the_exported_file(tmp_path):
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "docs" / "render_bridges.py"
    spec = importlib.util.spec_from_file_location("render_bridges", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    plume = bd.write_plume(tmp_path / "plume.h5")
    export_vtkhdf(plume, tmp_path / "p.vtkhdf", progress=False, kernel=concentration_on_grid)
    out = module.render(tmp_path / "p.vtkhdf", tmp_path / "fig.png", height=0.6, source=(0.0, 1.0))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    export_vtkhdf(bd.write_wind(tmp_path / "wind.h5"), tmp_path / "w.vtkhdf")
    with pytest.raises(SystemExit, match="no concentration"):
        module.render(tmp_path / "w.vtkhdf", tmp_path / "w.png")
