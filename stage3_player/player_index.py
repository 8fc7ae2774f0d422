"""Spatial index and numba kernels for the exact filament sum of the player.

One snapshot's filaments are *prepared* once (:func:`prepare_snapshot`): per-filament
amplitude, cutoff radius and voxel, sorted into a uniform hash grid by centre.  A query
point then visits only the index cells whose *influence box* (the bounding box of the
cutoff spheres of the filaments binned there) contains it, so the cost follows the
filaments near the point, not all of them.

Concentration of one filament (Farrell et al. 2002; DESIGN.md, stage 2)::

    C_i(x) = c0 * (sigma0 / sigma_i)^3 * exp(-r^2 / (2 sigma_i^2))   [ppm]

counted only when ``r < cutoff * sigma_i`` (strict) and, with line of sight on, when the
segment from the query point to the filament centre crosses no obstacle voxel.

Line of sight (Amanatides & Woo 1987 voxel traversal on the occupancy grid): the segment
is blocked when any voxel it passes through, both end voxels included, is an OBSTACLE.
Exact early accept: a 3-D summed-volume table of obstacle voxels tells in O(1) whether the
box of voxel indices spanned by the segment holds any obstacle; the traversal only visits
voxels inside that box, so an empty box means "visible" with the same answer the full
traversal would give.  Per query point, an obstacle-free box of voxels around it is grown
once; filaments centred inside it are visible at the cost of six integer comparisons.  A
segment whose box touches an obstacle is cut into pieces of a few voxels, each tested the
same way; only the pieces whose box touches an obstacle are traversed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from plumebench.stage1_wind.grid import OBSTACLE, Grid

# The summed-volume table costs 4 bytes per cell; above this many cells we skip it and
# always traverse (still exact, just slower).
MAX_SAT_CELLS = 40_000_000
# Bound on the number of index cells per snapshot (memory and build time).
MAX_INDEX_CELLS = 1 << 18
# Length of the pieces a blocked-looking segment is cut into, in voxels (see _visible).
PIECE_VOXELS = 4
# Columns of the float data of a prepared snapshot.
FX, FY, FZ, FR2, FINV, FAMP = range(6)


@dataclass
class Obstacles:
    """Occupancy data the line-of-sight kernel needs.

    Attributes
    ----------
    solid : (nx, ny, nz) uint8
        1 where the cell is an OBSTACLE.
    sat : (nx+1, ny+1, nz+1) int32
        Summed-volume table of ``solid`` (``sat[i, j, k]`` = solids with index < (i, j, k)),
        or a (1, 1, 1) dummy when the grid is too large (then ``has_sat`` is False).
    geom : (4,) float64
        origin x, y, z [m] and cell size [m].
    shape : (3,) int64
    """

    solid: np.ndarray
    sat: np.ndarray
    has_sat: bool
    geom: np.ndarray
    shape: np.ndarray

    @classmethod
    def from_occupancy(cls, grid: Grid, occupancy: np.ndarray) -> "Obstacles":
        solid = np.ascontiguousarray(occupancy == OBSTACLE, dtype=np.uint8)
        has_sat = solid.size <= MAX_SAT_CELLS
        if has_sat:
            sat = np.zeros(tuple(s + 1 for s in solid.shape), dtype=np.int32)
            sat[1:, 1:, 1:] = solid.cumsum(0, dtype=np.int32).cumsum(1).cumsum(2)
        else:
            sat = np.zeros((1, 1, 1), dtype=np.int32)
        geom = np.array([*grid.origin, grid.cell_size], dtype=np.float64)
        return cls(solid, sat, has_sat, geom, np.asarray(grid.shape, dtype=np.int64))


@dataclass
class PreparedSnapshot:
    """A snapshot ready for queries (see the module docstring).

    Attributes
    ----------
    fdata : (m, 6) float64
        x, y, z [m], cutoff radius squared [m^2], 1 / (2 sigma^2) [1/m^2], amplitude [ppm],
        sorted by index cell.
    fint : (m, 4) int32
        gas index, voxel i, j, k of the centre.
    cell_start : (n_cells + 1,) int64
        Filaments of index cell c are rows ``cell_start[c]:cell_start[c+1]``.
    cell_box : (n_cells, 6) float64
        Influence box of each cell: min x, y, z, max x, y, z [m] (empty cells: +inf/-inf).
    imeta : (5,) float64
        Index origin x, y, z [m], index cell size [m], largest cutoff radius [m].
    idims : (3,) int64
        Index cells per axis.
    n_filaments : int
        Filaments kept (with line of sight, those centred in a free in-grid voxel).
    """

    fdata: np.ndarray
    fint: np.ndarray
    cell_start: np.ndarray
    cell_box: np.ndarray
    imeta: np.ndarray
    idims: np.ndarray
    n_filaments: int

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.fdata, self.fint, self.cell_start, self.cell_box))


def prepare_snapshot(filaments: np.ndarray, sources: np.ndarray, grid: Grid, occupancy: np.ndarray,
                     cutoff_sigmas: float, line_of_sight: bool, obstacles: "Obstacles | None" = None
                     ) -> PreparedSnapshot:
    """Prepare one snapshot for exact queries.

    Parameters
    ----------
    filaments : (m, 5) float32
        x, y, z [m], sigma [m], source index (as stored in ``plume.h5``).
    sources : structured array
        The plume file's ``/sources`` table (c0_ppm [ppm], sigma0 [m], gas_index).
    grid, occupancy
        The plume's grid and labels.
    cutoff_sigmas : float
        Filaments count only within ``cutoff_sigmas * sigma`` of their centre.
    line_of_sight : bool
        When True, filaments centred outside the grid or in an obstacle voxel are dropped
        (they are never visible).
    obstacles : Obstacles, optional
        Pre-built from ``grid`` and ``occupancy`` (saves rebuilding it per snapshot).

    Raises
    ------
    ValueError
        A filament names a source the table lacks.
    """
    obst = obstacles if obstacles is not None else Obstacles.from_occupancy(grid, occupancy)
    fil = np.ascontiguousarray(filaments, dtype=np.float32).reshape(-1, 5)
    c0 = np.ascontiguousarray(sources["c0_ppm"], dtype=np.float64)
    s0 = np.ascontiguousarray(sources["sigma0"], dtype=np.float64)
    gas = np.ascontiguousarray(sources["gas_index"], dtype=np.int64)
    extent = np.asarray(grid.shape, dtype=np.float64) * grid.cell_size
    # Smallest index cell allowed: one voxel, and at most MAX_INDEX_CELLS cells.
    h_min = max(grid.cell_size, float(np.prod(extent) / MAX_INDEX_CELLS) ** (1.0 / 3.0))
    out = _prepare(fil, c0, s0, gas, float(cutoff_sigmas), bool(line_of_sight), obst.solid,
                   obst.geom, obst.shape, extent, h_min)
    bad, fdata, fint, cell_start, cell_box, imeta, idims = out
    if bad >= 0:
        raise ValueError(f"filament source index {bad} outside the sources table ({len(sources)} rows)")
    return PreparedSnapshot(fdata, fint, cell_start, cell_box, imeta, idims, fdata.shape[0])


@njit(cache=True)
def _prepare(fil, c0, s0, gas, cutoff, los, solid, geom, shape, extent, h_min):
    m_all = fil.shape[0]
    ns = c0.shape[0]
    h_grid = geom[3]
    keep = np.zeros(m_all, dtype=np.bool_)
    vox = np.empty((m_all, 3), dtype=np.int64)
    bad = -1
    m = 0
    rsum = 0.0
    rmax = 0.0
    for f in range(m_all):
        sig = np.float64(fil[f, 3])
        if not (sig > 0.0):                      # a filament needs a positive width
            continue
        src = int(fil[f, 4])
        if src < 0 or src >= ns or np.float64(src) != np.float64(fil[f, 4]):
            bad = src
            continue
        ok = True
        for a in range(3):
            v = int(math.floor((np.float64(fil[f, a]) - geom[a]) / h_grid))
            vox[f, a] = v
            if v < 0 or v >= shape[a]:
                ok = False
        if los:
            if not ok or solid[vox[f, 0], vox[f, 1], vox[f, 2]]:
                continue
        keep[f] = True
        m += 1
        r = cutoff * sig
        rsum += r
        if r > rmax:
            rmax = r
    # Index cell = the mean cutoff radius: a query visits about (2 rmax / h + 1)^3 cells,
    # most rejected by the influence-box test.  Measured on an 8,000-filament plume, smaller
    # cells (0.4-0.6 x) cost more in cell visits than they save in distance tests, larger
    # ones (1.5-2 x) the other way round.
    h = rsum / m if m > 0 else extent.max()
    if h < h_min:
        h = h_min
    ni = max(1, int(math.ceil(extent[0] / h - 1e-9)))
    nj = max(1, int(math.ceil(extent[1] / h - 1e-9)))
    nk = max(1, int(math.ceil(extent[2] / h - 1e-9)))
    ncell = ni * nj * nk
    cell = np.empty(m_all, dtype=np.int64)
    counts = np.zeros(ncell + 1, dtype=np.int64)
    box = np.empty((ncell, 6), dtype=np.float64)
    for c in range(ncell):
        for a in range(3):
            box[c, a] = np.inf
            box[c, 3 + a] = -np.inf
    for f in range(m_all):
        if not keep[f]:
            continue
        x = np.float64(fil[f, 0])
        y = np.float64(fil[f, 1])
        z = np.float64(fil[f, 2])
        # Clamp centres outside the grid into the edge cells: the cell nearest to a point
        # outside is still within its cutoff of any grid point it reaches.
        i = min(max(int(math.floor((x - geom[0]) / h)), 0), ni - 1)
        j = min(max(int(math.floor((y - geom[1]) / h)), 0), nj - 1)
        k = min(max(int(math.floor((z - geom[2]) / h)), 0), nk - 1)
        c = (i * nj + j) * nk + k
        cell[f] = c
        counts[c + 1] += 1
        r = cutoff * np.float64(fil[f, 3])
        for a in range(3):
            p = np.float64(fil[f, a])
            if p - r < box[c, a]:
                box[c, a] = p - r
            if p + r > box[c, 3 + a]:
                box[c, 3 + a] = p + r
    for c in range(ncell):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    fdata = np.empty((m, 6), dtype=np.float64)
    fint = np.empty((m, 4), dtype=np.int32)
    for f in range(m_all):
        if not keep[f]:
            continue
        row = fill[cell[f]]
        fill[cell[f]] += 1
        sig = np.float64(fil[f, 3])
        src = int(fil[f, 4])
        r = cutoff * sig
        fdata[row, 0] = np.float64(fil[f, 0])
        fdata[row, 1] = np.float64(fil[f, 1])
        fdata[row, 2] = np.float64(fil[f, 2])
        fdata[row, 3] = r * r
        fdata[row, 4] = 1.0 / (2.0 * sig * sig)
        q = s0[src] / sig
        fdata[row, 5] = c0[src] * (q * q * q)
        fint[row, 0] = gas[src]
        fint[row, 1] = vox[f, 0]
        fint[row, 2] = vox[f, 1]
        fint[row, 3] = vox[f, 2]
    imeta = np.array([geom[0], geom[1], geom[2], h, rmax])
    idims = np.array([ni, nj, nk], dtype=np.int64)
    return bad, fdata, fint, counts, box, imeta, idims


@njit(cache=True)
def _box_has_solid(sat, i0, j0, k0, i1, j1, k1):
    """Any solid among voxels [i0, i1] x [j0, j1] x [k0, k1] (inclusive)?"""
    i1 += 1
    j1 += 1
    k1 += 1
    s = (sat[i1, j1, k1] - sat[i0, j1, k1] - sat[i1, j0, k1] - sat[i1, j1, k0]
         + sat[i0, j0, k1] + sat[i0, j1, k0] + sat[i1, j0, k0] - sat[i0, j0, k0])
    return s != 0


@njit(cache=True)
def _visible(x, y, z, ia, ja, ka, cx, cy, cz, ib, jb, kb, solid, sat, has_sat, geom, shape):
    """Line of sight from (x, y, z) in voxel (ia, ja, ka) to (cx, cy, cz) in voxel (ib, jb, kb).

    Both end voxels are known to be free and inside the grid.  When the segment's voxel box
    holds an obstacle, the segment is cut into pieces about PIECE_VOXELS voxels long; a
    piece whose own box is obstacle-free is accepted, the others are traversed.  Pieces
    share their split points (and those points' voxels), so the union of the voxels they
    traverse is the whole segment's: the answer equals one traversal of the whole segment.
    """
    if not has_sat:
        return _traverse(x, y, z, ia, ja, ka, cx, cy, cz, ib, jb, kb, solid, geom, shape)
    if not _box_has_solid(sat, min(ia, ib), min(ja, jb), min(ka, kb),
                          max(ia, ib), max(ja, jb), max(ka, kb)):
        return True
    h = geom[3]
    dx = cx - x
    dy = cy - y
    dz = cz - z
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    n = int(length / (PIECE_VOXELS * h)) + 1
    if n == 1:
        return _traverse(x, y, z, ia, ja, ka, cx, cy, cz, ib, jb, kb, solid, geom, shape)
    px, py, pz, pi, pj, pk = x, y, z, ia, ja, ka
    for s in range(1, n + 1):
        if s == n:
            qx, qy, qz, qi, qj, qk = cx, cy, cz, ib, jb, kb
        else:
            t = s / n
            qx = x + t * dx
            qy = y + t * dy
            qz = z + t * dz
            qi = min(max(int(math.floor((qx - geom[0]) / h)), 0), shape[0] - 1)
            qj = min(max(int(math.floor((qy - geom[1]) / h)), 0), shape[1] - 1)
            qk = min(max(int(math.floor((qz - geom[2]) / h)), 0), shape[2] - 1)
        if _box_has_solid(sat, min(pi, qi), min(pj, qj), min(pk, qk), max(pi, qi), max(pj, qj), max(pk, qk)):
            if not _traverse(px, py, pz, pi, pj, pk, qx, qy, qz, qi, qj, qk, solid, geom, shape):
                return False
        px, py, pz, pi, pj, pk = qx, qy, qz, qi, qj, qk
    return True


@njit(cache=True)
def _traverse(x, y, z, ia, ja, ka, cx, cy, cz, ib, jb, kb, solid, geom, shape):
    """Amanatides-Woo traversal from (x, y, z) in voxel (ia, ja, ka) to (cx, cy, cz) in voxel
    (ib, jb, kb): False when a visited voxel (both ends included) is solid."""
    h = geom[3]
    dx = cx - x
    dy = cy - y
    dz = cz - z
    i, j, k = ia, ja, ka
    inf = np.inf
    if dx > 0:
        si = 1
        tdx = h / dx
        tmx = ((i + 1) * h + geom[0] - x) / dx
    elif dx < 0:
        si = -1
        tdx = -h / dx
        tmx = (i * h + geom[0] - x) / dx
    else:
        si = 0
        tdx = inf
        tmx = inf
    if dy > 0:
        sj = 1
        tdy = h / dy
        tmy = ((j + 1) * h + geom[1] - y) / dy
    elif dy < 0:
        sj = -1
        tdy = -h / dy
        tmy = (j * h + geom[1] - y) / dy
    else:
        sj = 0
        tdy = inf
        tmy = inf
    if dz > 0:
        sk = 1
        tdz = h / dz
        tmz = ((k + 1) * h + geom[2] - z) / dz
    elif dz < 0:
        sk = -1
        tdz = -h / dz
        tmz = (k * h + geom[2] - z) / dz
    else:
        sk = 0
        tdz = inf
        tmz = inf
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


@njit(cache=True)
def _free_box(i, j, k, reach, sat, shape):
    """An obstacle-free box of voxels around free voxel (i, j, k), at most ``reach`` voxels
    from it on each side, grown greedily face by face (summed-volume-table tests).

    Any segment between two points whose voxels lie in this box stays inside it (the box
    is convex), so it is visible without a traversal.
    """
    lo = np.array([i, j, k])
    hi = np.array([i, j, k])
    lim_lo = np.array([max(0, i - reach), max(0, j - reach), max(0, k - reach)])
    lim_hi = np.array([min(shape[0] - 1, i + reach), min(shape[1] - 1, j + reach),
                       min(shape[2] - 1, k + reach)])
    if not _box_has_solid(sat, lim_lo[0], lim_lo[1], lim_lo[2], lim_hi[0], lim_hi[1], lim_hi[2]):
        return lim_lo[0], lim_lo[1], lim_lo[2], lim_hi[0], lim_hi[1], lim_hi[2]   # open space
    for _ in range(2):
        for face in range(6):
            a = face // 2
            up = face % 2 == 1
            step = 8
            while step >= 1:
                nlo = lo.copy()
                nhi = hi.copy()
                if up:
                    if hi[a] >= lim_hi[a]:
                        break
                    nhi[a] = min(hi[a] + step, lim_hi[a])
                    nlo[a] = hi[a] + 1
                else:
                    if lo[a] <= lim_lo[a]:
                        break
                    nlo[a] = max(lo[a] - step, lim_lo[a])
                    nhi[a] = lo[a] - 1
                if _box_has_solid(sat, nlo[0], nlo[1], nlo[2], nhi[0], nhi[1], nhi[2]):
                    step //= 2
                elif up:
                    hi[a] = nhi[a]
                else:
                    lo[a] = nlo[a]
    return lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]


@njit(cache=True)
def _point_sum(x, y, z, ia, ja, ka, fb, weight, fdata, fint, cell_start, cell_box, imeta, idims,
               los, solid, sat, has_sat, geom, shape, out_row):
    """Add ``weight`` times the filament sum at one point to ``out_row`` (per gas).

    ``fb`` (7,) is a free voxel box around the point (see :func:`_free_box`): filaments
    centred in it are visible without further test; it is grown on first need
    (``fb[6]`` = 0: not yet; the reach is then ``-fb[0]`` voxels).
    """
    m = fdata.shape[0]
    if m == 0 or weight == 0.0:
        return
    ox, oy, oz, h, rmax = imeta[0], imeta[1], imeta[2], imeta[3], imeta[4]
    ni, nj, nk = idims[0], idims[1], idims[2]
    i0 = min(max(int(math.floor((x - rmax - ox) / h)), 0), ni - 1)
    i1 = min(max(int(math.floor((x + rmax - ox) / h)), 0), ni - 1)
    j0 = min(max(int(math.floor((y - rmax - oy) / h)), 0), nj - 1)
    j1 = min(max(int(math.floor((y + rmax - oy) / h)), 0), nj - 1)
    k0 = min(max(int(math.floor((z - rmax - oz) / h)), 0), nk - 1)
    k1 = min(max(int(math.floor((z + rmax - oz) / h)), 0), nk - 1)
    for ci in range(i0, i1 + 1):
        for cj in range(j0, j1 + 1):
            base = (ci * nj + cj) * nk
            for ck in range(k0, k1 + 1):
                c = base + ck
                if (x < cell_box[c, 0] or x > cell_box[c, 3] or y < cell_box[c, 1]
                        or y > cell_box[c, 4] or z < cell_box[c, 2] or z > cell_box[c, 5]):
                    continue
                for f in range(cell_start[c], cell_start[c + 1]):
                    dx = x - fdata[f, 0]
                    dy = y - fdata[f, 1]
                    dz = z - fdata[f, 2]
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 >= fdata[f, 3]:
                        continue
                    if los:
                        vi = fint[f, 1]
                        vj = fint[f, 2]
                        vk = fint[f, 3]
                        if fb[6] == 0:
                            fb[0], fb[1], fb[2], fb[3], fb[4], fb[5] = _free_box(ia, ja, ka, -fb[0], sat, shape)
                            fb[6] = 1
                        if not (fb[0] <= vi <= fb[3] and fb[1] <= vj <= fb[4] and fb[2] <= vk <= fb[5]):
                            if not _visible(x, y, z, ia, ja, ka, fdata[f, 0], fdata[f, 1], fdata[f, 2],
                                            vi, vj, vk, solid, sat, has_sat, geom, shape):
                                continue
                    out_row[fint[f, 0]] += weight * fdata[f, 5] * math.exp(-d2 * fdata[f, 4])


@njit(cache=True)
def _point_voxel(x, y, z, solid, geom, shape):
    """Voxel of a point, or (-1, -1, -1) when outside the grid or in an obstacle."""
    h = geom[3]
    i = int(math.floor((x - geom[0]) / h))
    j = int(math.floor((y - geom[1]) / h))
    k = int(math.floor((z - geom[2]) / h))
    if i < 0 or j < 0 or k < 0 or i >= shape[0] or j >= shape[1] or k >= shape[2]:
        return -1, -1, -1
    if solid[i, j, k]:
        return -1, -1, -1
    return i, j, k


@njit(cache=True)
def _sum_one(p, wa, a_fd, a_fi, a_cs, a_cb, a_im, a_id, wb, b_fd, b_fi, b_cs, b_cb, b_im, b_id,
             los, solid, sat, has_sat, geom, shape, out_row):
    x, y, z = p[0], p[1], p[2]
    i, j, k = _point_voxel(x, y, z, solid, geom, shape)
    if i < 0:
        return
    fb = np.empty(7, dtype=np.int64)
    if los and has_sat:
        fb[0] = -(int(math.ceil(max(a_im[4], b_im[4]) / geom[3])) + 1)   # reach, grown lazily
        fb[6] = 0
    else:
        fb[0] = fb[1] = fb[2] = 1
        fb[3] = fb[4] = fb[5] = 0          # empty box: every filament is tested
        fb[6] = 1
    _point_sum(x, y, z, i, j, k, fb, wa, a_fd, a_fi, a_cs, a_cb, a_im, a_id, los, solid, sat, has_sat,
               geom, shape, out_row)
    if wb != 0.0:
        _point_sum(x, y, z, i, j, k, fb, wb, b_fd, b_fi, b_cs, b_cb, b_im, b_id, los, solid, sat,
                   has_sat, geom, shape, out_row)


@njit(cache=True)
def sum_points_serial(points, wa, a_fd, a_fi, a_cs, a_cb, a_im, a_id,
                      wb, b_fd, b_fi, b_cs, b_cb, b_im, b_id,
                      los, solid, sat, has_sat, geom, shape, out):
    """``out[n, g] = wa * C_a(points[n])_g + wb * C_b(points[n])_g`` (two snapshots a, b).

    Points outside the grid or in an obstacle voxel get zero.  ``out`` must be zeroed.
    """
    for n in range(points.shape[0]):
        _sum_one(points[n], wa, a_fd, a_fi, a_cs, a_cb, a_im, a_id, wb, b_fd, b_fi, b_cs, b_cb,
                 b_im, b_id, los, solid, sat, has_sat, geom, shape, out[n])


@njit(cache=True, parallel=True)
def sum_points_parallel(points, wa, a_fd, a_fi, a_cs, a_cb, a_im, a_id,
                        wb, b_fd, b_fi, b_cs, b_cb, b_im, b_id,
                        los, solid, sat, has_sat, geom, shape, out):
    """Same as :func:`sum_points_serial`, points spread over threads."""
    for n in prange(points.shape[0]):
        _sum_one(points[n], wa, a_fd, a_fi, a_cs, a_cb, a_im, a_id, wb, b_fd, b_fi, b_cs, b_cb,
                 b_im, b_id, los, solid, sat, has_sat, geom, shape, out[n])


def snapshot_args(snap: PreparedSnapshot) -> tuple:
    """The kernel arguments of one prepared snapshot, in kernel order."""
    return (snap.fdata, snap.fint, snap.cell_start, snap.cell_box, snap.imeta, snap.idims)
