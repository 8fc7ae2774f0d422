"""A small progress bar on stderr for anything that takes more than a few seconds.

Usage::

    with Progress("dispersing", total=300.0, unit="s") as bar:
        for ...:
            bar.update(sim_time, live=n_live)       # absolute position + extra fields

The bar redraws at most ``min_interval`` times a second, shows position/total, rate and
an estimate of the time left, plus any keyword fields given to ``update``.  It is silent
when ``enabled`` is false (tests, library use) and prints plain lines instead of carriage
returns when stderr is not a terminal.
"""

from __future__ import annotations

import sys
import time
from typing import Any


def _fmt_seconds(s: float) -> str:
    if s != s or s == float("inf"):
        return "?"
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600}h{(s % 3600) // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class Progress:
    """Progress bar.

    Parameters
    ----------
    label : str
        What is being done.
    total : float
        End position (in ``unit``).
    unit : str
        Unit of the position (``"s"`` of simulated time, ``"trials"``, ...).
    enabled : bool or None
        Draw at all; ``None`` means "when stderr is a terminal or CI is unset".
    min_interval : float
        Seconds between redraws.
    """

    def __init__(self, label: str, total: float, unit: str = "", enabled: bool | None = True,
                 min_interval: float = 0.25, stream=None):
        self.label = label
        self.total = float(total)
        self.unit = unit
        self.stream = stream or sys.stderr
        self.enabled = bool(enabled) if enabled is not None else True
        self.min_interval = min_interval if self.stream.isatty() else max(min_interval, 5.0)
        self.start = time.perf_counter()
        self.last_draw = 0.0
        self.position = 0.0
        self.fields: dict[str, Any] = {}
        self._drawn = False

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, position: float, **fields: Any) -> None:
        """Set the absolute position (and optional extra fields); redraw if due."""
        self.position = float(position)
        self.fields.update(fields)
        now = time.perf_counter()
        if self.enabled and now - self.last_draw >= self.min_interval:
            self.last_draw = now
            self._draw(now)

    def advance(self, step: float = 1.0, **fields: Any) -> None:
        """Move the position by ``step``."""
        self.update(self.position + step, **fields)

    def _draw(self, now: float, final: bool = False) -> None:
        elapsed = now - self.start
        frac = min(max(self.position / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        width = 24
        filled = int(frac * width)
        bar = "#" * filled + "-" * (width - filled)
        left = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        extra = " ".join(f"{k}={v}" for k, v in self.fields.items())
        pos = f"{self.position:g}/{self.total:g}{self.unit}"
        text = (f"{self.label} [{bar}] {pos} {frac * 100:3.0f}% elapsed {_fmt_seconds(elapsed)}"
                f" left {_fmt_seconds(0 if final else left)} {extra}").rstrip()
        if self.stream.isatty():
            self.stream.write("\r" + text + "\x1b[K" + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """Draw the final state once."""
        if self.enabled:
            self._draw(time.perf_counter(), final=True)
            self.enabled = False
