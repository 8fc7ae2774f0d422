"""Bad plume files give one-line errors."""

import h5py
import numpy as np
import pytest
from player_plumes import write_plume

from plumebench.errors import FileFormatError, PlumebenchError
from plumebench.stage3_player.player import Player


def check_one_line(exc_info, *words):
    msg = str(exc_info.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg


def test_missing_file(tmp_path):
    with pytest.raises(FileFormatError) as e:
        Player(tmp_path / "nope.h5")
    check_one_line(e, "nope.h5", "not found")


def test_foreign_files(tmp_path):
    txt = tmp_path / "notes.h5"
    txt.write_text("hello")
    with pytest.raises(FileFormatError) as e:
        Player(txt)
    check_one_line(e, "notes.h5", "HDF5")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as fh:
        fh["x"] = np.arange(3)
    with pytest.raises(FileFormatError) as e:
        Player(other)
    check_one_line(e, "other.h5", "not a plumebench file")
    wind = tmp_path / "wind.h5"
    with h5py.File(wind, "w") as fh:
        fh.attrs["format"] = "plumebench.wind"
        fh.attrs["format_version"] = 1
    with pytest.raises(FileFormatError) as e:
        Player(wind)
    check_one_line(e, "wind.h5", "plumebench.wind", "plumebench.plume")


def test_other_version(tmp_path):
    path = write_plume(tmp_path / "p.h5", [(0.0, np.zeros((0, 5)))])
    with h5py.File(path, "r+") as fh:
        fh.attrs["format_version"] = 99
    with pytest.raises(PlumebenchError) as e:
        Player(path)
    check_one_line(e, "p.h5", "format_version 99", "newer")


def test_truncated_file(tmp_path):
    path = write_plume(tmp_path / "p.h5", [(0.0, np.zeros((3, 5)) + 0.5)])
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(FileFormatError) as e:
        Player(path)
    check_one_line(e, "p.h5")


def test_empty_snapshot_plays_zero(tmp_path):
    path = write_plume(tmp_path / "p.h5", [(0.0, np.zeros((0, 5))), (1.0, np.zeros((0, 5)))])
    with Player(path) as pl:
        assert np.all(pl.concentration(np.full((3, 3), 0.5), 0.5) == 0.0)
