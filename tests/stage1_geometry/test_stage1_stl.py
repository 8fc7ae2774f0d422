"""STL loading: ASCII and binary through trimesh; one-line errors naming the file."""

import struct

import numpy as np
import pytest
import trimesh

from plumebench.errors import FileFormatError, PlumebenchError
from plumebench.stage1_wind.stl import box_triangles, load_stl, open_edge_count


def _box_mesh(lo=(0, 0, 0), hi=(1, 2, 3)):
    tris = box_triangles(lo, hi)
    return trimesh.Trimesh(tris.reshape(-1, 3), np.arange(36).reshape(-1, 3), process=False)


def test_box_triangles_are_a_closed_outward_box():
    mesh = _box_mesh((1, 2, 3), (2, 4, 6))
    mesh.merge_vertices()
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(1 * 2 * 3)


@pytest.mark.parametrize("ascii_", [True, False])
def test_ascii_and_binary_stl_load_the_same_triangles(tmp_path, ascii_):
    mesh = _box_mesh((0.5, -1.0, 0.0), (1.5, 2.0, 2.5))
    path = tmp_path / "box.stl"
    path.write_bytes(trimesh.exchange.stl.export_stl_ascii(mesh).encode() if ascii_
                     else trimesh.exchange.stl.export_stl(mesh))
    head = path.read_bytes()[:5]
    assert (head == b"solid") == ascii_
    tris = load_stl(path)
    assert tris.dtype == np.float64 and tris.shape == (12, 3, 3)
    # binary STL stores float32: compare at float32 precision
    np.testing.assert_allclose(tris, mesh.triangles, atol=1e-6)
    tris2, m2 = load_stl(path, return_mesh=True)
    assert isinstance(m2, trimesh.Trimesh) and len(m2.faces) == 12


def test_binary_stl_whose_header_starts_with_solid(tmp_path):
    # Some exporters write "solid" into the binary header; the size rule must win.
    data = bytearray(trimesh.exchange.stl.export_stl(_box_mesh()))
    data[:5] = b"solid"
    path = tmp_path / "tricky.stl"
    path.write_bytes(bytes(data))
    assert load_stl(path).shape == (12, 3, 3)


def _one_line(exc, path):
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg
    assert isinstance(exc.value, PlumebenchError)
    return msg


def test_missing_stl(tmp_path):
    path = tmp_path / "nope.stl"
    with pytest.raises(FileFormatError) as exc:
        load_stl(path)
    assert "not found" in _one_line(exc, path)


def test_directory_instead_of_stl(tmp_path):
    with pytest.raises(FileFormatError) as exc:
        load_stl(tmp_path)
    assert "directory" in _one_line(exc, tmp_path)


@pytest.mark.parametrize("content", [b"", b"   \n\n"])
def test_empty_stl(tmp_path, content):
    path = tmp_path / "empty.stl"
    path.write_bytes(content)
    with pytest.raises(FileFormatError) as exc:
        load_stl(path)
    assert "empty" in _one_line(exc, path)


@pytest.mark.parametrize("content", [b"hello, this is a text file\n" * 5,
                                     bytes(range(256)) * 3,
                                     b"ply\nformat ascii 1.0\nelement vertex 0\nend_header\n"])
def test_not_an_stl(tmp_path, content):
    path = tmp_path / "foreign.stl"
    path.write_bytes(content)
    with pytest.raises(FileFormatError) as exc:
        load_stl(path)
    assert "not an STL" in _one_line(exc, path)


@pytest.mark.parametrize("content", [b"solid nothing\nendsolid nothing\n",
                                     b"\0" * 80 + struct.pack("<I", 0)])
def test_stl_without_triangles(tmp_path, content):
    path = tmp_path / "hollow.stl"
    path.write_bytes(content)
    with pytest.raises(FileFormatError) as exc:
        load_stl(path)
    assert "no triangles" in _one_line(exc, path)


def test_stl_with_nan_vertex(tmp_path):
    tris = box_triangles((0, 0, 0), (1, 1, 1)).astype(np.float32)
    tris[3, 1, 2] = np.nan
    rec = b"".join(np.zeros(3, "<f4").tobytes() + t.astype("<f4").tobytes() + b"\0\0" for t in tris)
    path = tmp_path / "nan.stl"
    path.write_bytes(b"\0" * 80 + struct.pack("<I", len(tris)) + rec)
    with pytest.raises(FileFormatError) as exc:
        load_stl(path)
    assert "non-finite" in _one_line(exc, path)


def test_open_edge_count():
    box = box_triangles((0, 0, 0), (1, 1, 1))
    assert open_edge_count(box) == 0
    assert open_edge_count(box.astype(np.float32)) == 0
    assert open_edge_count(box[:-1]) == 3
    assert open_edge_count(box[:-2]) == 4           # a square hole
    two = np.concatenate([box, box_triangles((2, 0, 0), (3, 1, 1))])
    assert open_edge_count(two) == 0
