"""`plumebench scene SCENARIO -o scene.stl [--force]`."""

import pytest

from plumebench import cli
from plumebench.stage1_wind.stl import load_stl


def _run(args, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(args)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_scene_export_and_no_overwrite(tmp_path, capsys):
    out = tmp_path / "maze.stl"
    code, stdout, _ = _run(["scene", "exp4_maze", "-o", str(out)], capsys)
    assert code == 0 and out.exists() and "triangles" in stdout
    tris = load_stl(out)
    assert tris.min(axis=(0, 1)) == pytest.approx((-0.2, -0.2, -0.2), abs=1e-6)
    before = out.read_bytes()
    code, _, err = _run(["scene", "exp3_central_obstacle", "-o", str(out)], capsys)
    assert code == 2 and "exists" in err and "--force" in err and err.count("\n") == 1
    assert out.read_bytes() == before
    code, _, _ = _run(["scene", "exp3_central_obstacle", "-o", str(out), "--force"], capsys)
    assert code == 0 and out.read_bytes() != before
    assert [p.name for p in tmp_path.iterdir()] == ["maze.stl"]  # no temp files left


def _bad(tmp_path, body):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    return path


@pytest.mark.parametrize("body,msg", [
    ('[environment]\ncell_size = -0.1\n[environment.scene]\nsize = [1.0, 1.0, 1.0]\n',
     "environment.cell_size: must be > 0"),
    ('[environment]\nobstacle_models = ["a.stl"]\n', "uses STL models"),
    ('[environment]\n[environment.scene]\nsize = [1.0, 1.0, 1.0]\n'
     'open_faces = ["x-", "x+", "y-", "y+", "z-", "z+"]\n', "no solid part"),
    ('[environment]\n[environment.scene]\nsize = [4.0, 3.0, 2.0]\n'
     '[[environment.scene.doors]]\nmin = [1.0, 1.0, 0.0]\nmax = [1.0, 2.0, 1.0]\n',
     "doors[0]: a flat door must lie on a wall"),
])
def test_scene_bad_input(tmp_path, capsys, body, msg):
    path = _bad(tmp_path, body)
    out = tmp_path / "scene.stl"
    code, _, err = _run(["scene", str(path), "-o", str(out)], capsys)
    assert code == 2 and msg in err and err.startswith("error:") and err.count("\n") == 1
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
