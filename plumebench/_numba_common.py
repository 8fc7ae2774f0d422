"""Numba helpers shared by stage 3's kernels: the voxel walk and the trilinear corner rule.

Leaf module (imports numba and numpy only).  Stage 2's compiled core
(``stage2_dispersion/_filament_core.c``) states the same corner rule in C; the tests check
it against the model (:mod:`plumebench.stage2_dispersion.model`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def dda_axis(d, i, h, origin, p):
    """One axis of the voxel walk: step sign, parameter distance between cell faces, and the
    parameter of the first face crossed, for a segment of extent ``d`` starting at ``p`` in
    cell ``i`` (cell edge ``h``, grid origin ``origin``)."""
    if d > 0:
        return 1, h / d, ((i + 1) * h + origin - p) / d
    if d < 0:
        return -1, -h / d, (i * h + origin - p) / d
    return 0, np.inf, np.inf


@njit(cache=True)
def voxel_walk_clear(x, y, z, ia, ja, ka, cx, cy, cz, ib, jb, kb, solid, geom, shape):
    """Amanatides-Woo traversal from (x, y, z) in voxel (ia, ja, ka) to (cx, cy, cz) in voxel
    (ib, jb, kb): False when a visited voxel (both ends included) is solid."""
    h = geom[3]
    i, j, k = ia, ja, ka
    si, tdx, tmx = dda_axis(cx - x, i, h, geom[0], x)
    sj, tdy, tmy = dda_axis(cy - y, j, h, geom[1], y)
    sk, tdz, tmz = dda_axis(cz - z, k, h, geom[2], z)
    nx, ny, nz = shape[0], shape[1], shape[2]
    while True:
        if solid[i, j, k]:
            return False
        if i == ib and j == jb and k == kb:
            return True
        if tmx <= tmy and tmx <= tmz:
            if tmx > 1.0:
                return True          # past the end (rounding at the end voxel's faces)
            i += si
            tmx += tdx
        elif tmy <= tmz:
            if tmy > 1.0:
                return True
            j += sj
            tmy += tdy
        else:
            if tmz > 1.0:
                return True
            k += sk
            tmz += tdz
        if i < 0 or j < 0 or k < 0 or i >= nx or j >= ny or k >= nz:
            return True              # only by rounding: both ends are inside the grid


@njit(cache=True, inline="always")
def trilinear_corner(x, origin, h, n):
    """Trilinear interpolation of a cell-centred field along one axis: the lower and upper
    cell indices and the upper one's weight for coordinate ``x`` [m] (cell centres at
    ``origin + (i + 0.5) h``; clamped to the ``n`` cells, holding the edge value)."""
    return trilinear_corner_cells((x - origin) / h - 0.5, n)


@njit(cache=True, inline="always")
def trilinear_corner_cells(f, n):
    """:func:`trilinear_corner` from the cell coordinate ``f`` = (x - origin) / h - 0.5
    (cell centres at whole ``f``): lower and upper cell index and the upper one's weight,
    clamped to the ``n`` cells."""
    i = int(math.floor(f))
    if i < 0:
        return 0, 0, 0.0
    if i >= n - 1:
        return n - 1, n - 1, 0.0
    return i, i + 1, f - i
