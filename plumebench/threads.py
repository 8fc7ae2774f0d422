"""The package's default thread count, one rule for every compiled part."""

from __future__ import annotations

import os

from plumebench.errors import ConfigError


def default_threads() -> int:
    """Threads a compiled loop uses when none is asked for: ``NUMBA_NUM_THREADS`` if set
    (numba's own knob, so one setting limits every stage), else the CPUs this process may
    run on."""
    value = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if value:
        try:
            n = int(value)
        except ValueError:
            raise ConfigError(f"NUMBA_NUM_THREADS: not a whole number: {value!r}") from None
        if n < 1:
            raise ConfigError(f"NUMBA_NUM_THREADS: must be >= 1, got {n}")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)
