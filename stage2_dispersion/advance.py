"""The filament update: every step between two snapshots in one compiled call.

One call of :meth:`Engine.run` releases the filaments of all its steps, moves every
filament through all of them (wind, buoyancy, random walk, collisions), drops the removed
ones and compacts the survivors in release order.  The work is done by the compiled core
(``_filament_core.c`` through :mod:`._core`); it is the fast twin of
:func:`plumebench.stage2_dispersion.model.reference_advance` (the tests compare them).

Why this shape (measured, see ``docs/guide/performance.md``): a call per step cost
~0.3 ms of Python dispatch (half the run time of small plumes), and each parallel region
is a point where a thread descheduled by other work stalls all the others.  Here the
filaments are independent between snapshots, so each filament chunk runs *all* the steps
of the call for its filaments: one parallel region per call, no barrier per step.  New
filaments are released first (serially, cheap) and appended with their birth step; a
chunk moves each filament from its birth step on.

Threads: the parallel path is one call too: the core wakes its own helper threads (POSIX
threads, started on first use), every thread takes chunk numbers from a shared atomic
counter, so a thread slowed by other work takes fewer, and idle helpers sleep on a
condition variable (after polling at most 100 us for the next call).  The call runs without the GIL, so Ctrl-C is handled
after it, never with the state half-moved.

Random numbers come from :mod:`.counter_rng` streams addressed by (key, step, filament
id, axis), drawn inside the loop, so the result is bit-identical whatever the number of
threads or chunks, the serial or the parallel path, or how many steps each call takes.

State arrays (all mutated in place; capacity ``cap`` rows): ``pos`` (cap, 3) float64 [m],
``birth_step`` (cap,) int64, ``src`` (cap,) int32, ``uid`` (cap,) int64 (the filament's
release serial number, its random stream address).
"""

from __future__ import annotations

import ctypes
from collections import namedtuple

import numpy as np

from . import _core
from ._streams import _ZIG_R, _ZIG_RATIO, _ZIG_X

#: Live filaments (the state arrays above).
Filaments = namedtuple("Filaments", "pos birth_step src uid")
#: Sources, one row each: ``shape`` int64 code, ``centre`` (ns, 3) [m], ``radius`` [m],
#: ``size`` (ns, 3) box edges [m], ``rate`` [1/s], ``start``/``stop`` [s] (stop inf = never),
#: ``poisson`` (bool: Poisson counts, else GADEN's deterministic accumulator).
Sources = namedtuple("Sources", "shape centre radius size rate start stop poisson")
#: Counters of the run: ``keys`` (3,) uint64 stream keys, ``accumulator`` (ns,) float64,
#: ``released`` / ``removed`` (ns,) int64 filaments per source so far, ``clock`` int64
#: [live filaments, steps taken, filament-steps done] (the call writes it last).
Counters = namedtuple("Counters", "keys accumulator released removed clock")
#: The flow and the geometry: ``vel`` (n_frames, nx, ny, nz, 3) float32 [m/s], ``occ`` labels,
#: ``blocked`` / ``clear`` masks (:mod:`.kernels`), ``origin`` (3,) [m], ``h`` cell size [m],
#: ``trilinear`` (else nearest), ``boundary_removes`` (grid faces are outlets, else walls);
#: ``vel4``: the same wind as the core reads it (:func:`padded_wind`; made when None).
Flow = namedtuple("Flow", "vel occ blocked clear origin h trilinear boundary_removes vel4", defaults=(None,))
#: Model constants: ``dt`` [s], ``walk_std`` = sqrt(2 K dt) [m], per source ``buoy_coef``
#: [m/s per ppm], ``c0`` [ppm], ``sigma0`` [m]; ``gamma`` [m^2/s].
Physics = namedtuple("Physics", "dt walk_std buoy_coef c0 sigma0 gamma")
#: The steps of one call, ``step0 .. step1 - 1``, each with its wind frames ``frame0`` /
#: ``frame1`` (int64) and weight ``weight`` on frame1.
Steps = namedtuple("Steps", "step0 step1 frame0 frame1 weight")

#: Source shapes as the core codes them.
POINT, SPHERE, BOX = 0, 1, 2
SHAPE_CODES = {"point": POINT, "sphere": SPHERE, "box": BOX}
#: Status codes of :meth:`Engine.run`.
OK, NEED_CAPACITY, NO_RELEASE_POSITION = 0, 1, 2
MAX_TRIES = 10_000  # release-position attempts per filament (rejection from the shape)
#: Below this many filament-steps per call the serial path runs: waking the helper threads
#: costs more than they save (tens of us per call, measured).
PARALLEL_MIN_WORK = 30_000
#: Chunks per thread on the parallel path: several, so that a thread slowed by other work
#: takes fewer and the last chunk leaves the other threads idle only briefly.
CHUNKS_PER_THREAD = 4


#: The core's update paths by level (``pb_set_simd``): one filament at a time, four lanes
#: (AVX2), eight lanes (AVX-512).
VECTOR_LEVELS = ("scalar", "avx2", "avx512")


def vector_path(enabled: bool | str | None = None) -> str | bool:
    """The core's update path: the scalar code, or filaments moved four at a time with AVX2
    or eight at a time with AVX-512 (for trilinear wind, on CPUs that have them).  Every
    path gives the same bits (the tests compare them).

    Parameters
    ----------
    enabled
        ``None`` only asks; ``True`` picks the best path this CPU has, ``False`` the scalar
        one (for this process); a name from :data:`VECTOR_LEVELS` picks that path, or the
        best below it when the CPU lacks it.  The environment variable ``PLUMEBENCH_SIMD``
        sets the starting path: ``0`` scalar, ``1`` at most AVX2, otherwise the best.

    Returns
    -------
    str or bool
        With a name: the name of the path now in force.  Otherwise (``None``, ``True``,
        ``False``): whether a vector path is in force, as before there were levels.
    """
    if isinstance(enabled, str):
        if enabled not in VECTOR_LEVELS:
            raise ValueError(f"vector_path: unknown path {enabled!r}; choose one of {', '.join(VECTOR_LEVELS)}")
        return VECTOR_LEVELS[_core.lib.pb_set_simd(VECTOR_LEVELS.index(enabled))]
    want = -1 if enabled is None else (len(VECTOR_LEVELS) - 1 if enabled else 0)
    return _core.lib.pb_set_simd(want) > 0


def vector_level() -> str:
    """The name (from :data:`VECTOR_LEVELS`) of the update path now in force."""
    return VECTOR_LEVELS[_core.lib.pb_set_simd(-1)]


def padded_wind(vel: np.ndarray) -> np.ndarray:
    """The wind (n_frames, nx, ny, nz, 3) [m/s] as the core reads it: float32 (..., 4) with a
    zero 4th component, so a cell is one aligned 16-byte load (``vel4[..., :3]`` is a view
    of the wind itself)."""
    vel = np.asarray(vel)
    if vel.ndim != 5 or vel.shape[4] != 3:
        raise ValueError(f"wind: need (n_frames, nx, ny, nz, 3) values, got {vel.shape}")
    out = np.zeros(vel.shape[:4] + (4,), dtype=np.float32)
    out[..., :3] = vel
    return out


def flow_model(flow: Flow, inv_h: float | None = None) -> tuple[_core.Model, list]:
    """A core :class:`~._core.Model` holding ``flow`` (the other fields zero) and the arrays
    it points into (keep them alive while the model is used)."""
    m = _core.Model()
    vel = padded_wind(flow.vel) if flow.vel4 is None else flow.vel4
    if vel.shape != tuple(flow.vel.shape[:4]) + (4,):
        raise ValueError(f"vel4 {vel.shape} does not hold the wind {flow.vel.shape}")
    m.vel = _core.address(vel, np.float32, "wind")
    m.n_frames, m.nx, m.ny, m.nz = vel.shape[:4]
    if tuple(flow.occ.shape) != tuple(vel.shape[1:4]):
        raise ValueError(f"wind {vel.shape} does not match the occupancy grid {flow.occ.shape}")
    for name in ("occ", "blocked", "clear"):
        arr = getattr(flow, name)
        if arr.shape != flow.occ.shape:
            raise ValueError(f"{name} mask {arr.shape} does not match the occupancy grid {flow.occ.shape}")
        setattr(m, name, _core.address(arr, np.uint8, name))
    m.origin[:] = [float(v) for v in flow.origin]
    m.h = float(flow.h)
    m.inv_h = 1.0 / m.h if inv_h is None else float(inv_h)
    m.trilinear, m.boundary_removes = int(bool(flow.trilinear)), int(bool(flow.boundary_removes))
    m.zig_x, m.zig_ratio, m.zig_r = _ZIG_X.ctypes.data, _ZIG_RATIO.ctypes.data, float(_ZIG_R)
    return m, [vel, flow.occ, flow.blocked, flow.clear, _ZIG_X, _ZIG_RATIO]


class Engine:
    """One run's model for the compiled core: flow, physics, sources, counters and the
    filament arrays (:meth:`bind` after they are reallocated).  The arrays are used in
    place; the engine keeps references to them."""

    def __init__(self, flow: Flow, phys: Physics, sources: Sources, counters: Counters, fil: Filaments):
        m, self._keep = flow_model(flow)
        ns = len(sources.rate)
        per_source = dict(buoy_coef=phys.buoy_coef, c0=phys.c0, sigma0=phys.sigma0, radius=sources.radius,
                          rate=sources.rate, start=sources.start, stop=sources.stop,
                          accumulator=counters.accumulator)
        for name, arr in per_source.items():
            if arr.shape != (ns,):
                raise ValueError(f"{name}: {arr.shape} values for {ns} sources")
            setattr(m, name, _core.address(arr, np.float64, name))
        for name, arr in (("released", counters.released), ("removed", counters.removed)):
            setattr(m, name, _core.address(arr, np.int64, name))
        m.shape = _core.address(sources.shape, np.int64, "shape")
        m.centre = _core.address(sources.centre, np.float64, "centre")
        m.size = _core.address(sources.size, np.float64, "size")
        if sources.centre.shape != (ns, 3) or sources.size.shape != (ns, 3) or sources.shape.shape != (ns,):
            raise ValueError("source table: shape, centre and size need one row per source")
        m.keys = _core.address(counters.keys, np.uint64, "keys")
        m.clock = _core.address(counters.clock, np.int64, "clock")
        m.dt, m.walk_std, m.gamma = float(phys.dt), float(phys.walk_std), float(phys.gamma)
        m.n_sources, m.poisson = ns, int(bool(sources.poisson))
        self._keep += [*per_source.values(), counters.released, counters.removed, sources.shape, sources.centre,
                       sources.size, counters.keys, counters.clock]
        self.model = m
        self.n_sources = ns
        self._value = np.zeros(1, dtype=np.int64)
        self._scratch = np.zeros(2 + ns, dtype=np.int64)
        self._model_address = ctypes.addressof(m)
        self._value_address, self._scratch_address = self._value.ctypes.data, self._scratch.ctypes.data
        self._per_length: dict = {}  # steps per call -> see _steps_struct
        self._fil: Filaments | None = None
        self.bind(fil)

    def _steps_struct(self, steps: Steps, k: int) -> _core.Steps:
        """The core's view of ``steps``: a struct and key buffer kept per call length, its
        frame pointers set again only when the arrays are other objects than last time (a
        steady wind passes the same ones at every call; ~10 us of numpy per call saved)."""
        if k not in self._per_length:
            keys = np.empty(k, dtype=np.uint64)
            # [struct, its key buffer, the frame arrays given, their int64/float64 copies]
            self._per_length[k] = [_core.Steps(step_keys=keys.ctypes.data), keys, None, None]
        entry = self._per_length[k]
        st, _, given, _ = entry
        arrays = (steps.frame0, steps.frame1, steps.weight)
        if given is None or any(a is not b for a, b in zip(arrays, given)):
            frame0 = np.ascontiguousarray(steps.frame0, dtype=np.int64)
            frame1 = np.ascontiguousarray(steps.frame1, dtype=np.int64)
            weight = np.ascontiguousarray(steps.weight, dtype=np.float64)
            if frame0.shape != (k,) or frame1.shape != (k,) or weight.shape != (k,):
                raise ValueError(f"steps {steps.step0}..{steps.step1}: need {k} frames and weights")
            st.frame0, st.frame1, st.weight = frame0.ctypes.data, frame1.ctypes.data, weight.ctypes.data
            entry[2], entry[3] = arrays, (frame0, frame1, weight)  # both stay alive with the struct
        st.step0, st.step1 = steps.step0, steps.step1
        return st

    def bind(self, fil: Filaments) -> None:
        """Point the core at (new) filament arrays of one capacity."""
        cap = fil.pos.shape[0]
        if fil.pos.shape != (cap, 3) or any(a.shape != (cap,) for a in fil[1:]):
            raise ValueError("filament arrays of different capacities")
        m = self.model
        m.pos = _core.address(fil.pos, np.float64, "pos")
        m.birth_step = _core.address(fil.birth_step, np.int64, "birth_step")
        m.uid = _core.address(fil.uid, np.int64, "uid")
        m.src = _core.address(fil.src, np.int32, "src")
        m.cap = cap
        self._fil = fil

    def run(self, n: int, steps: Steps, threads: int = 1) -> tuple[int, int]:
        """Release and move the filaments of rows ``0:n`` through ``steps``: (status, value)
        = (OK, live filaments), (NEED_CAPACITY, rows needed: :meth:`bind` larger arrays and
        call again; nothing was changed) or (NO_RELEASE_POSITION, source index).  With
        ``threads`` > 1 the rows are split into :data:`CHUNKS_PER_THREAD` chunks per thread moved
        in parallel."""
        k = steps.step1 - steps.step0
        st = self._steps_struct(steps, k)
        m_addr, st_addr = self._model_address, ctypes.addressof(st)
        value = self._value
        ns = self.n_sources
        if threads <= 1:
            status = _core.lib.pb_advance_serial(m_addr, st_addr, n, self._value_address, self._scratch_address)
            return status, int(value[0])
        n_chunks = CHUNKS_PER_THREAD * threads
        ends, work = np.zeros(n_chunks, dtype=np.int64), np.zeros(n_chunks, dtype=np.int64)
        removed = np.zeros((n_chunks, ns), dtype=np.int64)
        status = _core.lib.pb_advance_parallel(m_addr, st_addr, n, threads, n_chunks, self._value_address,
                                               ends.ctypes.data, work.ctypes.data, removed.ctypes.data)
        return status, int(value[0])
