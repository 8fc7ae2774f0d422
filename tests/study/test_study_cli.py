"""Bad input to `experiment`, `study` and `demo`: one-line errors, exit code 2."""

import pytest

from plumebench.cli import main


def _exit(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err
    return info.value.code, err


def test_unknown_experiment(capsys, tmp_path):
    code, err = _exit(["experiment", "exp9_nowhere", "-o", str(tmp_path / "x")], capsys)
    assert code == 2
    assert "unknown experiment" in err and "exp9_nowhere" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("trials", ["0", "-3"])
def test_trials_must_be_positive(capsys, tmp_path, trials):
    code, err = _exit(["experiment", "exp3_central_obstacle", "--trials", trials, "-o", str(tmp_path / "x")], capsys)
    assert code == 2 and "--trials" in err and "must be > 0" in err
    code, err = _exit(["study", "--trials", trials, "-o", str(tmp_path / "s")], capsys)
    assert code == 2 and "--trials" in err
    code, err = _exit(["demo", "--trials", trials, "-o", str(tmp_path / "d")], capsys)
    assert code == 2 and "--trials" in err


def test_output_folder_not_writable(capsys, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    code, err = _exit(["experiment", "exp3_central_obstacle", "-o", str(blocker / "sub")], capsys)
    assert code == 2 and "cannot create output folder" in err
    code, err = _exit(["experiment", "exp3_central_obstacle", "-o", str(blocker)], capsys)
    assert code == 2 and "not a folder" in err
    assert blocker.read_text() == "not a folder"


def test_bad_workers_backend_and_algorithm(capsys, tmp_path):
    code, err = _exit(["experiment", "exp3_central_obstacle", "--workers", "0", "-o", str(tmp_path / "x")], capsys)
    assert code == 2 and "--workers" in err
    code, err = _exit(["experiment", "exp3_central_obstacle", "--backend", "ray", "-o", str(tmp_path / "x")], capsys)
    assert code == 2
    code, err = _exit(["experiment", "exp3_central_obstacle", "--algorithms", "nope",
                       "-o", str(tmp_path / "x")], capsys)
    assert code == 2 and "unknown algorithm 'nope'" in err


def test_commands_are_registered():
    from plumebench.cli import cli

    for name in ("experiment", "study", "demo"):
        assert name in cli.commands


def test_output_folder_without_write_permission(capsys, tmp_path, monkeypatch):
    # As root every folder is writable, so simulate the permission check failing.
    import plumebench.study.records as records

    monkeypatch.setattr(records.os, "access", lambda path, mode: False)
    code, err = _exit(["experiment", "exp3_central_obstacle", "-o", str(tmp_path / "ro")], capsys)
    assert code == 2 and err.strip() == f"error: {tmp_path / 'ro'}: output folder is not writable"
