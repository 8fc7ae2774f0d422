"""The package's default thread count (plumebench.threads)."""

import os

import pytest

from plumebench.errors import ConfigError
from plumebench.threads import default_threads


def test_numba_num_threads_sets_the_default(monkeypatch):
    monkeypatch.setenv("NUMBA_NUM_THREADS", "3")
    assert default_threads() == 3
    monkeypatch.delenv("NUMBA_NUM_THREADS")
    assert default_threads() == len(os.sched_getaffinity(0))


@pytest.mark.parametrize("value", ["two", "0", "-1", "1.5"])
def test_a_bad_numba_num_threads_is_a_one_line_config_error(monkeypatch, value):
    monkeypatch.setenv("NUMBA_NUM_THREADS", value)
    with pytest.raises(ConfigError, match="NUMBA_NUM_THREADS") as exc:
        default_threads()
    assert "\n" not in str(exc.value)
