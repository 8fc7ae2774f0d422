"""In-memory filament simulation: state, stepping, snapshots, checkpoint state.

:class:`Simulation` is what :func:`plumebench.stage2_dispersion.run.run_dispersion` drives
and what tests use directly (no files needed).  Time is integer steps of ``dt``: step
``k`` starts at ``t = k dt``; snapshot ``s`` is the state after
``warmup_steps + s * steps_per_snapshot`` steps.  The steps run in compiled calls of
:mod:`.advance`, up to one snapshot interval each; the state is consistent between any
two calls (a call updates it as a whole), so Ctrl-C never leaves it half-stepped, and
where a run is split into calls never changes its result.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import asdict
from typing import Sequence

import numpy as np

from plumebench.errors import ConfigError
from plumebench.threads import default_threads
from plumebench.formats.grid import OBSTACLE
from plumebench.formats.windfile import WindData, frame_weights
from . import advance, kernels
from .config import DispersionConfig, SourceConfig
from ._streams import N_KEYS, keys_from_generator
from .gases import specific_gravity
from .model import (
    air_molar_density, buoyancy_coefficient, filament_moles)
from .sources import validate_sources


class CFLWarning(UserWarning):
    """max|u| dt exceeds the cell size: filaments jump over cells each step."""


def _whole_steps(value: float, dt: float, name: str, where: str) -> int:
    ratio = value / dt
    steps = int(round(ratio))
    if abs(ratio - steps) > 1e-6 * max(1.0, ratio):
        raise ConfigError(f"{where}dispersion.{name}: {value} s is not a whole number of steps of dt = {dt} s")
    return steps


class Simulation:
    """A filament dispersion run held in memory.

    Parameters
    ----------
    wind : WindData
        Grid, occupancy and wind frames (wind [m/s] is zeroed in obstacle cells).
    sources : sequence of SourceConfig
    dispersion : DispersionConfig
    seed : int or None
        Overrides ``dispersion.seed``.
    duration : float or None
        Overrides ``dispersion.duration`` [s].
    where : str
        Names the scenario in error messages.
    threads : int or None
        Threads of the filament update (None: :func:`plumebench.threads.default_threads`);
        results do not depend on it.

    Attributes
    ----------
    n_live : int
    step_index : int
    released_count, removed_count : (n_sources,) int64
        Filaments released / removed (outlet or domain exit) so far.
    moles_per_filament : (n_sources,) float64 [mol]
    gases : list of str
        Distinct gas names; ``source_gas[s]`` indexes it.
    """

    def __init__(self, wind: WindData, sources: Sequence[SourceConfig], dispersion: DispersionConfig,
                 seed: int | None = None, duration: float | None = None, where: str = "",
                 threads: int | None = None):
        pre = f"{where}: " if where else ""
        if duration is not None and not duration > 0:
            raise ConfigError(f"{pre}duration: must be > 0, got {duration}")
        cfg = dispersion
        self.config = cfg
        self.seed = int(cfg.seed if seed is None else seed)
        if self.seed < 0:
            raise ConfigError(f"{pre}seed: must be >= 0, got {self.seed}")
        self.duration = float(cfg.duration if duration is None else duration)
        self.dt = float(cfg.dt)
        self.grid = wind.grid
        self.occupancy = np.ascontiguousarray(wind.occupancy, dtype=np.uint8)
        vel = np.array(wind.velocity, dtype=np.float32, copy=True)
        if vel.ndim == 4:
            vel = vel[None]
        vel[:, self.occupancy == OBSTACLE] = 0.0
        # The core's copy (16-byte cells); ``velocity`` is a view of it, not a second copy.
        self._velocity4 = advance.padded_wind(vel)
        del vel
        self.velocity = self._velocity4[..., :3]
        self.frame_interval = float(wind.frame_interval)
        self.loop = wind.loop
        self.sources = validate_sources(sources, self.grid, self.occupancy, where)
        self.steps_per_snapshot = max(1, _whole_steps(cfg.snapshot_interval, self.dt, "snapshot_interval", pre))
        self.warmup_steps = _whole_steps(cfg.warmup, self.dt, "warmup", pre)
        self.n_snapshots = int(math.floor(self.duration / cfg.snapshot_interval + 1e-9)) + 1
        self.total_steps = self.warmup_steps + (self.n_snapshots - 1) * self.steps_per_snapshot
        self.origin = np.asarray(self.grid.origin, dtype=np.float64)
        self.h = float(self.grid.cell_size)
        self.n_air = air_molar_density(cfg.temperature, cfg.pressure)
        self.walk_std = math.sqrt(2.0 * cfg.eddy_diffusivity * self.dt)
        self.trilinear = cfg.space_interpolation == "trilinear"
        self.boundary_removes = cfg.boundary == "outlet"
        ns = len(self.sources)
        self.c0 = np.array([s.config.c0_ppm for s in self.sources], dtype=np.float64)
        self.sigma0 = np.array([s.config.sigma0 for s in self.sources], dtype=np.float64)
        self.rate = np.array([s.config.rate for s in self.sources], dtype=np.float64)
        self.moles_per_filament = np.array(
            [filament_moles(s.config.c0_ppm, s.config.sigma0, cfg.temperature, cfg.pressure)
             for s in self.sources])
        self.buoy_coef = np.array([buoyancy_coefficient(specific_gravity(s.gas)) if cfg.buoyancy else 0.0
                                   for s in self.sources], dtype=np.float64)
        self.gases: list[str] = []
        for s in self.sources:
            if s.gas not in self.gases:
                self.gases.append(s.gas)
        self.source_gas = np.array([self.gases.index(s.gas) for s in self.sources], dtype=np.int64)
        if threads is not None and threads < 1:
            raise ConfigError(f"{pre}threads: must be >= 1, got {threads}")
        self.threads = threads or default_threads()
        # Every random draw comes from counter-based streams (:mod:`.counter_rng`) whose
        # keys are drawn from the run's seeded numpy Generator.
        self.stream_keys = keys_from_generator(np.random.Generator(np.random.PCG64(self.seed)))
        self.flow = advance.Flow(self.velocity, self.occupancy, kernels.blocked_mask(self.occupancy),
                                 kernels.clear_mask(self.occupancy), self.origin, self.h, self.trilinear,
                                 self.boundary_removes, self._velocity4)
        self.physics = advance.Physics(self.dt, self.walk_std, self.buoy_coef, self.c0, self.sigma0,
                                       float(cfg.gamma))
        self.source_table = advance.Sources(
            np.array([advance.SHAPE_CODES[s.config.shape] for s in self.sources], dtype=np.int64),
            np.array([s.config.position for s in self.sources], dtype=np.float64).reshape(ns, 3),
            np.array([s.config.radius for s in self.sources], dtype=np.float64),
            np.array([s.config.size for s in self.sources], dtype=np.float64).reshape(ns, 3),
            self.rate, np.array([s.config.start for s in self.sources], dtype=np.float64),
            np.array([s.stop for s in self.sources], dtype=np.float64), cfg.release == "poisson")
        # clock = [live filaments, steps taken, filament-steps done], written by the compiled
        # call itself, so the state is updated as a whole.
        self._clock = np.zeros(3, dtype=np.int64)
        self.counters = advance.Counters(self.stream_keys, np.zeros(ns), np.zeros(ns, dtype=np.int64),
                                         np.zeros(ns, dtype=np.int64), self._clock)
        self.fil = self._allocate(1024)
        self.engine = advance.Engine(self.flow, self.physics, self.source_table, self.counters, self.fil)
        self._steady_frames: dict = {}
        self._path_cost: list = [None, None]  # wall s per filament-step: serial, parallel
        self._path_calls = [0, 0]  # calls timed per path (the first is not counted)
        self._path_samples: list = [[], []]  # the last _COST_SAMPLES of each path
        self._write_samples: list = [[], []]  # the writing after them (charge_to_last_call)
        self._last_path: int | None = None  # the path of the last timed call
        self._last_recorded = False  # whether that call's time was counted
        self._last_work = 0  # its filament-steps (0: the path choice did not apply)
        self._eligible_calls = 0
        self._check_cfl(pre)

    # ----------------------------------------------------------------- set-up helpers
    def _check_cfl(self, pre: str) -> None:
        umax = 0.0
        for frame in self.velocity:
            umax = max(umax, float(np.sqrt(np.max(np.einsum("...i,...i->...", frame, frame)))))
        self.max_wind_speed = umax
        if umax * self.dt > self.h:
            warnings.warn(f"{pre}dispersion.dt: max|u| dt = {umax:.3g} m/s * {self.dt} s = {umax * self.dt:.3g} m "
                          f"exceeds the cell size {self.h} m (CFL > 1); consider dt <= {self.h / umax:.3g} s",
                          CFLWarning, stacklevel=3)

    @property
    def time(self) -> float:
        """Simulated time [s] of the current state."""
        return self.step_index * self.dt

    def snapshot_step(self, index: int) -> int:
        """Step count at which snapshot ``index`` is taken."""
        return self.warmup_steps + index * self.steps_per_snapshot

    def snapshot_time(self, index: int) -> float:
        """Time [s] of snapshot ``index``."""
        return self.snapshot_step(index) * self.dt

    @property
    def stationary_window(self) -> tuple[float, float]:
        """(first, last) snapshot time [s]: the developed part a player may loop over."""
        return self.snapshot_time(0), self.snapshot_time(self.n_snapshots - 1)

    # ----------------------------------------------------------------- state
    @property
    def n_live(self) -> int:
        """Live filaments."""
        return int(self._clock[0])

    @property
    def step_index(self) -> int:
        """Steps taken."""
        return int(self._clock[1])

    @property
    def filament_steps(self) -> int:
        """Filament updates done by this object (benchmarks)."""
        return int(self._clock[2])

    @property
    def accumulator(self) -> np.ndarray:
        """Fractional filaments carried over per source (deterministic release)."""
        return self.counters.accumulator

    @property
    def released_count(self) -> np.ndarray:
        return self.counters.released

    @property
    def removed_count(self) -> np.ndarray:
        return self.counters.removed

    @property
    def pos(self) -> np.ndarray:
        return self.fil.pos

    @property
    def src(self) -> np.ndarray:
        return self.fil.src

    @staticmethod
    def _allocate(cap: int) -> advance.Filaments:
        return advance.Filaments(np.zeros((cap, 3)), np.zeros(cap, dtype=np.int64), np.zeros(cap, dtype=np.int32),
                                 np.zeros(cap, dtype=np.int64))

    def _ensure_capacity(self, n: int) -> None:
        cap = self.fil.pos.shape[0]
        if n <= cap:
            return
        grown = self._allocate(max(n, 2 * cap))
        for old, new in zip(self.fil, grown):
            new[: self.n_live] = old[: self.n_live]
        self.engine.bind(grown)
        self.fil = grown  # one assignment: an interrupt never sees half-grown arrays

    # ----------------------------------------------------------------- stepping
    def _steps(self, step0: int, step1: int) -> advance.Steps:
        n = step1 - step0
        if self.velocity.shape[0] == 1:  # steady wind: frame 0 throughout (cached: ~30 us per call)
            if n not in self._steady_frames:
                self._steady_frames[n] = (np.zeros(n, dtype=np.int64), np.zeros(n))
            zeros, weights = self._steady_frames[n]
            return advance.Steps(step0, step1, zeros, zeros, weights)
        mode = "nearest" if self.config.time_interpolation == "nearest" else "linear"
        frames = np.array([frame_weights(k * self.dt, self.velocity.shape[0], self.frame_interval, self.loop, mode)
                           for k in range(step0, step1)]).reshape(-1, 3)
        return advance.Steps(step0, step1, frames[:, 0].astype(np.int64), frames[:, 1].astype(np.int64),
                             np.ascontiguousarray(frames[:, 2]))

    def advance(self, target_step: int) -> None:
        """Take the steps up to ``target_step`` (at most one snapshot interval) in one
        compiled call: release, move, remove, compact."""
        step0 = self.step_index
        step1 = min(int(target_step), step0 + self.steps_per_snapshot)
        if step1 <= step0:
            return
        steps = self._steps(step0, step1)
        threads = self.threads
        while True:
            n = self.n_live
            work = n * (step1 - step0)
            eligible = threads > 1 and work >= max(1, advance.PARALLEL_MIN_WORK)
            parallel = eligible and self._choose_parallel()
            t0 = time.perf_counter()
            status, value = self.engine.run(n, steps, threads if parallel else 1)
            if status == advance.NEED_CAPACITY:
                self._ensure_capacity(int(value))
                continue
            if status == advance.NO_RELEASE_POSITION:
                raise ConfigError(f"sources[{int(value)}]: no free release position found in "
                                  f"{advance.MAX_TRIES} tries")
            break
        self._last_work = work if eligible else 0
        if eligible:
            self._record_cost(parallel, (time.perf_counter() - t0) / work)

    def charge_to_last_call(self, seconds: float) -> None:
        """Count ``seconds`` [s] of work that followed the last :meth:`advance` (writing its
        snapshot) in the cost of the path it took.  The path choice then weighs the whole
        snapshot interval: with writing, two update threads slow the background compression
        down, and that time shows up here rather than in the call."""
        path = self._last_path
        if not self._last_work or not self._last_recorded:  # a counted call has samples
            return
        # Kept apart from the calls' times and averaged whole: a snapshot that stores a
        # compressed chunk costs several times one that does not (one in about eight), and
        # that is exactly the time the other threads' competition adds.
        writing = self._write_samples[path]
        writing.append(seconds / self._last_work)
        del writing[:-self._WRITE_SAMPLES]
        self._path_cost[path] = self._path_mean(path)

    # Path choice.  Both paths give bit-identical results, so the faster one can be picked
    # at run time: the measured wall time per filament-step of each, the slower one retried
    # for _PROBE_CALLS calls every _PROBE_EVERY calls.  What was measured (reference case,
    # 2 threads, each path forced, CPU hogs beside; 15 Dec 2026):
    # - idle, the parallel path is 1.25-1.45x faster; beside one CPU hog the serial one can
    #   be (407 against 503 ms), beside two the parallel one is again (524-548 against
    #   673-678 ms);
    # - on a busy machine a call's time has a heavy tail (beside two hogs the serial path's
    #   median call was 16 ns per filament-step, its mean 28; the parallel path's 20 and 21):
    #   only the mean ranks the paths by what the run takes, so the cost is a mean - of the
    #   last _COST_SAMPLES calls without the slowest one, so that a single call slowed by
    #   another process does not send an idle run to the slower path for a whole period;
    # - the first call after a switch pays for the switch (waking the sleeping helper
    #   threads: milliseconds on a busy machine), which biased every one-call probe of the
    #   parallel path; it is not counted, so a probe is two calls;
    # - even so, the parallel path's probes read high beside two hogs, so the serial path is
    #   taken only when it measures clearly faster (_SERIAL_MARGIN).  Whole runs, path
    #   chosen / serial / parallel forced (two each): idle 238-255 / 391-424 / 262-272 ms,
    #   one hog 422-460 / 396-417 / 502-549, two hogs 508-550 / 638-642 / 498-617 (the
    #   median of 3 calls used before: 603-744 beside two hogs).
    _COST_SAMPLES = 8
    _WRITE_SAMPLES = 32  # snapshots: about four compressed chunks stored
    _PROBE_EVERY = 64
    _SERIAL_MARGIN = 0.85
    _PROBE_CALLS = 2  # a probe of the serial path costs ~1.2 calls: ~2 % of a 2-thread run

    def _choose_parallel(self) -> bool:
        serial, parallel = self._path_cost
        self._eligible_calls += 1
        if parallel is None or serial is None:
            return parallel is None
        probe = self._eligible_calls % self._PROBE_EVERY < self._PROBE_CALLS
        return (serial >= self._SERIAL_MARGIN * parallel) != probe

    def _record_cost(self, parallel: bool, seconds_per_step: float) -> None:
        path = int(parallel)
        self._path_calls[path] += 1
        switched, self._last_path = self._last_path != path, path
        self._last_recorded = not switched
        if switched:
            # The first call of a path, and the first after the other path ran, pays one-off
            # costs (starting or waking the helper threads) that would bias the choice
            # against it; it is not counted.
            return
        recent = self._path_samples[path]
        recent.append(seconds_per_step)
        del recent[:-self._COST_SAMPLES]
        self._path_cost[path] = self._path_mean(path)

    def _path_mean(self, path: int) -> float:
        """A path's cost [s per filament-step]: the mean of its last calls without the
        slowest one, plus the mean writing time that followed its calls."""
        recent, writing = self._path_samples[path], self._write_samples[path]
        kept = sorted(recent)[:-1] if len(recent) > 2 else recent  # without the slowest call
        return sum(kept) / len(kept) + (sum(writing) / len(writing) if writing else 0.0)

    def step(self) -> None:
        """Release, then move every filament by one step."""
        self.advance(self.step_index + 1)

    def advance_to_step(self, step_index: int) -> None:
        """Step until ``step_index`` steps have been taken."""
        while self.step_index < step_index:
            self.advance(step_index)

    def snapshots(self):
        """Run to the end, yielding ``(index, time, filaments)`` at each remaining snapshot."""
        first = 0
        while first < self.n_snapshots and self.snapshot_step(first) < self.step_index:
            first += 1
        for index in range(first, self.n_snapshots):
            self.advance_to_step(self.snapshot_step(index))
            yield index, self.time, self.filaments()

    # ----------------------------------------------------------------- outputs
    def filaments(self) -> np.ndarray:
        """Live filaments as stored: float32 (n, 5) = x, y, z [m], sigma [m], source."""
        return kernels.pack_output(self.fil.pos, self.fil.birth_step, self.fil.src, self.n_live, self.step_index,
                                   self.dt, self.sigma0,
                                   float(self.config.gamma), self.origin, self.h,
                                   self.config.output_mantissa_bits)

    def live_positions(self) -> np.ndarray:
        """Full-precision centres (n, 3) [m] of the live filaments (a copy)."""
        return self.pos[: self.n_live].copy()

    def released_moles(self) -> np.ndarray:
        """Moles released so far per source [mol]."""
        return self.released_count * self.moles_per_filament

    def removed_moles(self) -> np.ndarray:
        """Moles removed (outlets, domain exit) so far per source [mol]."""
        return self.removed_count * self.moles_per_filament

    def live_moles(self) -> np.ndarray:
        """Moles held by the live filaments per source [mol]."""
        counts = np.bincount(self.src[: self.n_live], minlength=len(self.sources))
        return counts * self.moles_per_filament

    def parameters(self) -> dict:
        """Every model/time parameter of the run (stored as the file's ``parameters``)."""
        cfg = asdict(self.config)
        cfg.update(seed=self.seed, duration=self.duration)
        cfg.update(n_air=self.n_air, walk_std=self.walk_std, steps_per_snapshot=self.steps_per_snapshot,
                   warmup_steps=self.warmup_steps, n_snapshots=self.n_snapshots,
                   max_wind_speed=self.max_wind_speed,
                   sources=[dict(asdict(s.config), gas=s.gas) for s in self.sources])
        return cfg

    # ----------------------------------------------------------------- checkpoint state
    def get_state(self) -> dict:
        """Everything needed to continue bit-identically (arrays are copies).

        Valid between any two compiled calls: the random streams are addressed by step and
        filament id, so the three stream keys are the whole random state."""
        n = self.n_live
        return {
            "pos": self.fil.pos[:n].copy(), "birth_step": self.fil.birth_step[:n].copy(),
            "src": self.fil.src[:n].copy(), "uid": self.fil.uid[:n].copy(),
            "accumulator": self.accumulator.copy(), "released_count": self.released_count.copy(),
            "removed_count": self.removed_count.copy(), "step_index": self.step_index,
            "rng_state": json.dumps({"splitmix64_keys": [int(k) for k in self.stream_keys]}),
        }

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state`."""
        rng_state = json.loads(state["rng_state"])
        keys = rng_state.get("splitmix64_keys") if isinstance(rng_state, dict) else None
        if keys is None or len(keys) != N_KEYS:
            raise ValueError("checkpoint from another plumebench version (no counter-based stream keys)")
        if [int(k) for k in keys] != [int(k) for k in self.stream_keys]:
            raise ValueError("checkpoint made with another seed")
        n = int(len(state["birth_step"]))
        self._clock[:2] = 0
        self._ensure_capacity(n)
        for name, arr in zip(advance.Filaments._fields, self.fil):
            arr[:n] = state[name]
        self.accumulator[:] = state["accumulator"]
        self.released_count[:] = state["released_count"]
        self.removed_count[:] = state["removed_count"]
        self._clock[:2] = (n, int(state["step_index"]))
