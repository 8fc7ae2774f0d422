"""Concentration of a filament snapshot on the grid's cells (numba kernel).

C = sum over the filaments of c0 (sigma0 / sigma)^3 exp(-r^2 / (2 sigma^2)), cut at a
radius of some sigmas: what stage 2 writes as its optional concentration grids and what
the dataset exporters (VTK, ROS bags) show.  Kept apart from the filament core so a stage 2
run that writes no grid never loads numba.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from plumebench.formats.grid import OBSTACLE, Grid


@numba.njit(cache=True, error_model="numpy")
def _splat(fil, c0, sigma0, source_gas, origin, h, cutoff, out, zslice, height):
    n_gas, nx, ny = out.shape[0], out.shape[1], out.shape[2]
    nz = out.shape[3]
    for f in range(fil.shape[0]):
        s = int(fil[f, 4])
        g = source_gas[s]
        sig = np.float64(fil[f, 3])
        x = np.float64(fil[f, 0])
        y = np.float64(fil[f, 1])
        z = np.float64(fil[f, 2])
        rc = cutoff * sig
        rc2 = rc * rc
        peak = c0[s] * (sigma0[s] / sig) ** 3
        inv = -0.5 / (sig * sig)
        i_lo = max(0, int(math.ceil((x - rc - origin[0]) / h - 0.5)))
        i_hi = min(nx - 1, int(math.floor((x + rc - origin[0]) / h - 0.5)))
        j_lo = max(0, int(math.ceil((y - rc - origin[1]) / h - 0.5)))
        j_hi = min(ny - 1, int(math.floor((y + rc - origin[1]) / h - 0.5)))
        if zslice:
            dz = height - z
            if dz * dz > rc2:
                continue
            k_lo = 0
            k_hi = 0
        else:
            k_lo = max(0, int(math.ceil((z - rc - origin[2]) / h - 0.5)))
            k_hi = min(nz - 1, int(math.floor((z + rc - origin[2]) / h - 0.5)))
        for i in range(i_lo, i_hi + 1):
            dx = origin[0] + (i + 0.5) * h - x
            for j in range(j_lo, j_hi + 1):
                dy = origin[1] + (j + 0.5) * h - y
                r2xy = dx * dx + dy * dy
                if r2xy > rc2:
                    continue
                for k in range(k_lo, k_hi + 1):
                    if not zslice:
                        dz = origin[2] + (k + 0.5) * h - z
                    r2 = r2xy + dz * dz
                    if r2 <= rc2:
                        out[g, i, j, k] += peak * math.exp(r2 * inv)


def _prepare(filaments, c0, sigma0, source_gas):
    fil = np.ascontiguousarray(filaments, dtype=np.float32).reshape(-1, 5)
    c0 = np.ascontiguousarray(np.atleast_1d(c0), dtype=np.float64)
    sigma0 = np.ascontiguousarray(np.atleast_1d(sigma0), dtype=np.float64)
    if source_gas is None:
        gas = np.zeros(len(c0), dtype=np.int64)
        n_gas = 1
    else:
        gas = np.ascontiguousarray(source_gas, dtype=np.int64)
        n_gas = int(gas.max()) + 1 if len(gas) else 1
    if fil.shape[0] and int(fil[:, 4].max()) >= len(c0):
        raise ValueError(f"filament source index {int(fil[:, 4].max())} >= {len(c0)} sources")
    return fil, c0, sigma0, gas, n_gas


def concentration_on_grid(filaments, c0, sigma0, grid: Grid, cutoff_sigmas: float = 3.0,
                          source_gas=None, occupancy=None) -> np.ndarray:
    """Concentration [ppm] of a filament snapshot at the grid's cell centres.

    C = sum_i c0[s_i] (sigma0[s_i] / sigma_i)^3 exp(-r^2 / (2 sigma_i^2)), over the
    filaments with r <= ``cutoff_sigmas`` * sigma_i (no line-of-sight test).

    Parameters
    ----------
    filaments : (m, 5) float32
        x, y, z [m], sigma [m], source index (as ``PlumeFile.snapshot``).
    c0 : (n_sources,) float
        Centre concentration of a new filament per source [ppm].
    sigma0 : (n_sources,) float
        Initial width per source [m].
    grid : Grid
    cutoff_sigmas : float
        Cutoff radius in units of sigma (GADEN: 3 in gaden_core, 5 in the ROS player).
    source_gas : (n_sources,) int or None
        Gas index of each source; given, the result has a leading gas axis.
    occupancy : (nx, ny, nz) uint8 or None
        If given, obstacle cells are set to 0.

    Returns
    -------
    (nx, ny, nz) float32, or (n_gas, nx, ny, nz) when ``source_gas`` is given.
    """
    fil, c0, sigma0, gas, n_gas = _prepare(filaments, c0, sigma0, source_gas)
    out = np.zeros((n_gas,) + tuple(grid.shape), dtype=np.float64)
    _splat(fil, c0, sigma0, gas, np.asarray(grid.origin, dtype=np.float64), float(grid.cell_size),
           float(cutoff_sigmas), out, False, 0.0)
    if occupancy is not None:
        out[:, occupancy == OBSTACLE] = 0.0
    out = out.astype(np.float32)
    return out if source_gas is not None else out[0]


def concentration_on_slice(filaments, c0, sigma0, grid: Grid, height: float, cutoff_sigmas: float = 3.0,
                           source_gas=None, occupancy=None) -> np.ndarray:
    """Like :func:`concentration_on_grid` on the horizontal plane z = ``height`` [m], at the
    cell centres' x, y.  Returns (nx, ny) float32, or (n_gas, nx, ny) with ``source_gas``.
    ``occupancy`` zeroes the columns whose cell at ``height`` is an obstacle."""
    fil, c0, sigma0, gas, n_gas = _prepare(filaments, c0, sigma0, source_gas)
    nx, ny, nz = grid.shape
    out = np.zeros((n_gas, nx, ny, 1), dtype=np.float64)
    _splat(fil, c0, sigma0, gas, np.asarray(grid.origin, dtype=np.float64), float(grid.cell_size),
           float(cutoff_sigmas), out, True, float(height))
    out = out[..., 0]
    if occupancy is not None:
        k = int(math.floor((height - grid.origin[2]) / grid.cell_size))
        if 0 <= k < nz:
            out[:, occupancy[:, :, k] == OBSTACLE] = 0.0
    out = out.astype(np.float32)
    return out if source_gas is not None else out[0]
