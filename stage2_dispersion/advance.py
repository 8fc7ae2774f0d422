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

Threads: the parallel path hands chunks to Python threads that call the core (ctypes
releases the GIL); they take chunk numbers from a shared atomic counter, so a thread
slowed by other work takes fewer, and idle threads sleep on a lock (no spinning).

Random numbers come from :mod:`.counter_rng` streams addressed by (key, step, filament
id, axis), drawn inside the loop, so the result is bit-identical whatever the number of
threads or chunks, the serial or the parallel path, or how many steps each call takes.

State arrays (all mutated in place; capacity ``cap`` rows): ``pos`` (cap, 3) float64 [m],
``birth_step`` (cap,) int64, ``src`` (cap,) int32, ``uid`` (cap,) int64 (the filament's
release serial number, its random stream address).
"""

from __future__ import annotations

import ctypes
import threading
from collections import namedtuple
from concurrent.futures import ThreadPoolExecutor, wait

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
#: Below this many filament-steps per call the serial path runs: handing chunks to other
#: threads costs more than they save (~20-40 us per call, measured).
PARALLEL_MIN_WORK = 30_000
#: Chunks per thread on the parallel path: several, so that a thread slowed by other work
#: takes fewer and the last chunk leaves the other threads idle only briefly.
CHUNKS_PER_THREAD = 4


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


_pool_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_size = 0


def _workers(n: int) -> ThreadPoolExecutor:
    """The shared pool of helper threads, grown to at least ``n``."""
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < n:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="plumebench-stage2")
            _pool_size = n
        return _pool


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
        self._fil: Filaments | None = None
        self.bind(fil)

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
        frame0 = np.ascontiguousarray(steps.frame0, dtype=np.int64)
        frame1 = np.ascontiguousarray(steps.frame1, dtype=np.int64)
        weight = np.ascontiguousarray(steps.weight, dtype=np.float64)
        if frame0.shape != (k,) or frame1.shape != (k,) or weight.shape != (k,):
            raise ValueError(f"steps {steps.step0}..{steps.step1}: need {k} frames and weights")
        keys = np.empty(k, dtype=np.uint64)
        st = _core.Steps(steps.step0, steps.step1, frame0.ctypes.data, frame1.ctypes.data, weight.ctypes.data,
                         keys.ctypes.data)
        m_addr, st_addr = ctypes.addressof(self.model), ctypes.addressof(st)
        value = self._value
        ns = self.n_sources
        if threads <= 1:
            scratch = np.zeros(2 + ns, dtype=np.int64)
            status = _core.lib.pb_advance_serial(m_addr, st_addr, n, value.ctypes.data, scratch.ctypes.data)
            return status, int(value[0])
        status = _core.lib.pb_release(m_addr, st_addr, n, value.ctypes.data)
        if status != OK:
            return status, int(value[0])
        total = int(value[0])
        n_chunks = CHUNKS_PER_THREAD * threads
        counter = np.zeros(1, dtype=np.int64)
        ends, work = np.zeros(n_chunks, dtype=np.int64), np.zeros(n_chunks, dtype=np.int64)
        removed = np.zeros((n_chunks, ns), dtype=np.int64)
        args = (m_addr, st_addr, total, n_chunks, counter.ctypes.data, ends.ctypes.data, work.ctypes.data,
                removed.ctypes.data)
        helpers = [_workers(threads - 1).submit(_core.lib.pb_move_chunks, *args) for _ in range(threads - 1)]
        # Ctrl-C must not leave the state half-moved: the call is finished (every chunk
        # moved, the gaps closed) before the interrupt goes on.
        interrupted = None
        try:
            _core.lib.pb_move_chunks(*args)
        except KeyboardInterrupt as exc:  # raised after the call returned, or before it began:
            interrupted = exc             # either way this takes the chunks left, if any
            _core.lib.pb_move_chunks(*args)
        interrupted = _wait_through_interrupts(helpers) or interrupted
        alive = _core.lib.pb_finish(m_addr, st_addr, total, n_chunks, ends.ctypes.data, work.ctypes.data,
                                    removed.ctypes.data)
        if interrupted is not None:
            raise interrupted
        return OK, int(alive)


def _wait_through_interrupts(futures) -> KeyboardInterrupt | None:
    """Wait for every helper thread's call, even through Ctrl-C (returned, for the caller
    to raise once the call is complete)."""
    interrupted = None
    while True:
        try:
            wait(futures)
            break
        except KeyboardInterrupt as exc:
            interrupted = exc
    for f in futures:
        f.result()
    return interrupted
