"""The filament model's kernels as Python calls: wind interpolation, the collision walk,
output packing, and the masks of the collision fast paths.

The readable statement of the model is :mod:`plumebench.stage2_dispersion.model`; the
fast twins are in the compiled core (``_filament_core.c``), which :mod:`.advance` runs a
whole snapshot interval at a time.  The functions here call the same compiled code one
point at a time (the tests compare them with the model) and pack snapshots for the file.

Conventions: positions [m] float64; the wind is the wind file's float32
``(n_frames, nx, ny, nz, 3)`` array [m/s] at cell centres (zero in obstacle cells); the
occupancy labels are those of :mod:`plumebench.formats.grid`.
"""

from __future__ import annotations

import ctypes

import numpy as np

from plumebench.formats.grid import OBSTACLE, OUTLET
from . import _core
from .advance import Flow, flow_model

MOVED, REMOVED = 0, 1


def _point_call(flow: Flow, inv_h: float, fn, *args):
    m, keep = flow_model(flow, inv_h)
    result = fn(ctypes.addressof(m), *args)
    del keep
    return result


def wind_at(px, py, pz, vel, f0, f1, w, origin, inv_h, trilinear):
    """Air velocity [m/s] at one point, blended between frames ``f0`` and ``f1`` of ``vel``
    with weight ``w`` on ``f1``.

    Trilinear: between the 8 surrounding cell centres (clamped at the grid's edge, so the
    field is constant over the outer half cell; obstacle cells hold zero wind, so the wind
    tapers to half its value at a wall face).  Nearest (GADEN): the wind of the cell
    containing the point.
    """
    vel = np.ascontiguousarray(vel, dtype=np.float32)
    occ = np.zeros(vel.shape[1:4], dtype=np.uint8)
    flow = Flow(vel, occ, occ, occ, np.asarray(origin, dtype=np.float64), 1.0 / inv_h, trilinear, False)
    p = np.array([px, py, pz], dtype=np.float64)
    u = np.zeros(3)
    _point_call(flow, inv_h, _core.lib.pb_wind_at, p.ctypes.data, int(f0), int(f1), float(w), u.ctypes.data)
    return float(u[0]), float(u[1]), float(u[2])


def move(px, py, pz, ax, ay, az, rx, ry, rz, occ, blocked, clear, origin, h, inv_h, boundary_removes):
    """Move a filament centre from (px, py, pz) by the advective displacement (ax, ay, az)
    plus the random-walk displacement (rx, ry, rz) [m], resolving collisions.

    The segment is followed face by face through the grid.  Crossing into an obstacle cell
    (or, with ``boundary_removes`` false, out of the grid) stops the motion at the face;
    the rest of the advective part continues in the plane of the face (sliding along the
    wall, as GADEN v3) while the rest of the random-walk part is mirrored (reflected) off
    the face, so that a closed box without wind keeps filaments uniformly spread at any dt.
    Crossing into an outlet cell (or out of the grid when ``boundary_removes``) removes the
    filament.  Inlet cells are free.  The centre never ends in a solid cell; the final
    position is clamped into the tracked cell against rounding.  ``blocked`` (uint8, 1 =
    obstacle or outlet) and ``clear`` (:func:`clear_mask`) serve the fast paths of moves
    that cannot touch a blocked cell.  Returns (MOVED or REMOVED, x, y, z).
    """
    occ = np.ascontiguousarray(occ, dtype=np.uint8)
    vel = np.zeros((1,) + occ.shape + (3,), dtype=np.float32)
    flow = Flow(vel, occ, np.ascontiguousarray(blocked, dtype=np.uint8), np.ascontiguousarray(clear, dtype=np.uint8),
                np.asarray(origin, dtype=np.float64), float(h), True, boundary_removes)
    p = np.array([px, py, pz], dtype=np.float64)
    a = np.array([ax, ay, az], dtype=np.float64)
    r = np.array([rx, ry, rz], dtype=np.float64)
    status = _point_call(flow, inv_h, _core.lib.pb_move_one, p.ctypes.data, a.ctypes.data, r.ctypes.data)
    return int(status), float(p[0]), float(p[1]), float(p[2])


def blocked_mask(occ: np.ndarray) -> np.ndarray:
    """uint8 grid: 1 where a filament may not go (obstacle, outlet), 0 elsewhere."""
    return np.ascontiguousarray(((occ == OBSTACLE) | (occ == OUTLET)).astype(np.uint8))


def _erode_cube(open_: np.ndarray, r: int) -> np.ndarray:
    """Cells whose whole (2r+1)^3 block is ``open_`` and inside the grid: the erosion by a
    cube, done axis by axis (a cube is the product of three segments)."""
    out = open_
    for axis in range(3):
        n = out.shape[axis]
        eroded = np.zeros_like(out)
        if n > 2 * r:
            core = [slice(None)] * 3
            core[axis] = slice(r, n - r)
            acc = np.ones_like(out[tuple(core)])
            for shift in range(-r, r + 1):
                part = [slice(None)] * 3
                part[axis] = slice(r + shift, n - r + shift)
                acc &= out[tuple(part)]
            eroded[tuple(core)] = acc
        out = eroded
    return out


def clear_mask(occ: np.ndarray) -> np.ndarray:
    """uint8 grid: the reach of :func:`move`'s fastest path at each cell: 2 where
    every cell within 2 cells along each axis (the 5 x 5 x 5 block) is inside the grid and
    not blocked, else 1 where the 3 x 3 x 3 block is, else 0."""
    open_ = blocked_mask(occ) == 0
    reach = np.zeros(occ.shape, dtype=np.uint8)
    for r in (1, 2):
        reach[_erode_cube(open_, r)] = r
    return np.ascontiguousarray(reach)


def pack_output(pos, birth_step, src, n, step, dt, sigma0, gamma, origin, h, mantissa_bits=23):
    """Filaments as the file stores them: float32 (n, 5) = x, y, z [m], sigma [m], source.

    ``birth_step`` (int64) is the step each filament was released at, ``step`` the current
    step and ``dt`` [s] the step length: a filament's age is (step - birth_step) dt.

    ``mantissa_bits`` < 23 rounds x, y, z and sigma to that many mantissa bits (relative
    precision 2^-(bits+1)); rounding never moves a centre into another cell.
    """
    out = np.empty((n, 5), dtype=np.float32)
    if n:
        origin = np.ascontiguousarray(origin, dtype=np.float64)
        sigma0 = np.ascontiguousarray(sigma0, dtype=np.float64)
        if pos.shape[0] < n or birth_step.shape[0] < n or src.shape[0] < n:
            raise ValueError(f"pack_output: {n} rows asked of arrays of {pos.shape[0]}, {birth_step.shape[0]}, "
                             f"{src.shape[0]} rows")
        _core.lib.pb_pack_output(_core.address(pos, np.float64, "pos"),
                                 _core.address(birth_step, np.int64, "birth_step"),
                                 _core.address(src, np.int32, "src"), int(n), int(step), float(dt),
                                 sigma0.ctypes.data, float(gamma), origin.ctypes.data, float(h),
                                 23 - int(mantissa_bits), out.ctypes.data)
    return out




def step_normals_of(step_key, uids) -> np.ndarray:
    """The compiled core's three standard normals of each filament ``uids`` (uint64) in the
    step whose noise key is ``step_key``: (n, 3), the same bits as
    :func:`.counter_rng.step_normals_of` (the tests compare them)."""
    uids = np.ascontiguousarray(uids, dtype=np.uint64)
    out = np.empty((uids.shape[0], 3))
    occ = np.zeros((1, 1, 1), dtype=np.uint8)
    flow = Flow(np.zeros((1, 1, 1, 1, 3), dtype=np.float32), occ, occ, occ, np.zeros(3), 1.0, True, False)
    _point_call(flow, 1.0, _core.lib.pb_step_normals, int(step_key), uids.ctypes.data, uids.shape[0],
                out.ctypes.data)
    return out


def poisson_count(key, mean: float) -> int:
    """The compiled core's Poisson(``mean``) count from stream ``key`` (as
    :func:`.counter_rng.poisson_count`)."""
    return int(_core.lib.pb_poisson_count(int(key), float(mean)))
