"""Schema of a scenario's ``[wind]`` table."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from plumebench.schema import FieldError, spec

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class WindConfig:
    """``[wind]``: how the wind field is made.

    ``type``:
    - ``uniform``: ``velocity`` [m/s] everywhere free;
    - ``homogeneous``: spatially uniform, time-varying: mean ``speed`` [m/s] towards
      ``direction_deg`` (degrees counter-clockwise from +x, the way the air goes) plus a
      seeded fluctuation (``speed_std`` [m/s], ``direction_std_deg``, ``correlation_time`` [s])
      or a periodic meander (``meander_amplitude_deg``, ``meander_period`` [s]);
    - ``steady``: potential flow from inlet cells (speed ``inlet_speed`` [m/s]) to outlets;
    - ``csv``: ParaView cell-centre CSV exports ``<csv_prefix>_<i>.csv`` (path relative to
      the scenario file; a prefix naming one existing ``.csv`` file is a single frame),
      frame ``i`` at ``i * frame_interval``.

    ``loop = [from, to]`` (inclusive frame indices) repeats those frames after the last one
    (homogeneous and csv wind); without it the last frame holds.  Wind frames are at
    ``t = 0, frame_interval, ...``; homogeneous wind has ``floor(duration / frame_interval) + 1``
    frames.  Reference: ``docs/sections/wind.md``.
    """

    type: Literal["uniform", "homogeneous", "steady", "csv"] = "uniform"
    velocity: Vec3 = (0.0, 0.0, 0.0)
    speed: float = spec(1.0, ge=0, doc="mean speed [m/s] (homogeneous)")
    direction_deg: float = spec(0.0, doc="mean direction the air moves to [deg from +x, CCW]")
    speed_std: float = spec(0.0, ge=0, doc="std of speed fluctuation [m/s]")
    direction_std_deg: float = spec(0.0, ge=0, doc="std of direction fluctuation [deg]")
    correlation_time: float = spec(10.0, gt=0, doc="fluctuation correlation time [s]")
    meander_amplitude_deg: float = spec(0.0, ge=0, doc="periodic meander amplitude [deg]")
    meander_period: float = spec(60.0, gt=0, doc="periodic meander period [s]")
    vertical: float = spec(0.0, doc="vertical component w [m/s] (homogeneous)")
    frame_interval: float = spec(1.0, gt=0, doc="time between wind frames [s]")
    duration: float = spec(0.0, ge=0, doc="time span covered by frames [s]; 0 = one frame")
    loop: tuple[int, int] | None = None
    seed: int = spec(0, ge=0, doc="seed of the fluctuation")
    inlet_speed: float = spec(1.0, gt=0, doc="inflow speed normal to the inlet [m/s] (steady)")
    csv_prefix: str | None = None

    def validate(self):
        if self.type == "csv" and not self.csv_prefix:
            raise FieldError("csv_prefix", "required when type = 'csv'")
        if self.loop is not None and not (0 <= self.loop[0] <= self.loop[1]):
            raise FieldError("loop", f"must be [from, to] with 0 <= from <= to, got {list(self.loop)}")
