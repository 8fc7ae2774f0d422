"""Steady, obstacle-aware wind: potential flow from inlet cells to outlet cells on the voxel grid.

The air velocity is ``u = -grad(phi)`` with ``laplace(phi) = 0`` in the open cells (free,
inlet and outlet).  Finite volumes on the grid, unknowns at cell centres (7-point operator
over open cells only):

- walls: faces between an open cell and an obstacle cell, and faces on the domain boundary,
  carry no flux (Neumann ``d phi / dn = 0``), except
- inflow faces: the faces of an inlet region on the domain boundary carry the prescribed
  ``inlet_speed`` [m/s] into the domain, normal to the face.  An inlet region that does not
  touch the domain boundary - e.g. a vent modelled inside the box - takes its inflow
  through its faces that touch obstacle cells instead;
- outflow faces: ``phi = 0`` on the faces of outlet cells on the domain boundary (a door
  cut through the outer wall, an open face of an outdoor area).  An outlet region without
  such a face is held at ``phi = 0`` in its cells (a sink);
- only faces that open into the domain count as inflow/outflow faces: from the face, the
  straight line inwards through the region's cells must reach an open cell.  Door jambs,
  and the edges of an inlet layer that spans a whole face of the box, stay walls.

Velocities are first computed on the cell faces (``-(phi_n - phi_c) / h``), where the
discrete mass balance of every cell holds to the solver tolerance, so the volume flux
through any cross-section equals the inflow; the cell-centre velocity is the mean of the
two opposite faces on each axis.  Obstacle cells get zero.

Potential flow has no viscosity, separation or jets: it bends around obstacles and follows
corridors, which is what plume tracking needs from a steady indoor flow; it is not CFD.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse.linalg import LinearOperator, cg, splu

from plumebench.errors import ConfigError, PlumebenchError
from plumebench.formats.grid import INLET, OBSTACLE, OUTLET

_SIX = ndimage.generate_binary_structure(3, 1)


@dataclass
class FlowStats:
    """Diagnostics of a potential-flow solve.

    Attributes
    ----------
    n_unknowns : int
        Cells solved for.
    n_inflow_faces, n_outflow_faces : int
        Faces with prescribed inflow / ``phi = 0``.
    inlet_flux : float
        Volume inflow [m^3/s] (= inlet_speed * h^2 * n_inflow_faces).
    iterations : int
        Conjugate-gradient iterations.
    relative_residual : float
        ``|b - A phi| / |b|`` at the end (conjugate gradients preconditioned by
        :class:`AggregationMultigrid`).
    max_imbalance : float
        Largest net face flux of any cell [m^3/s] (mass-balance error).
    seconds : float
        Wall time of assembly + solve + velocities [s].
    """

    n_unknowns: int = 0
    n_inflow_faces: int = 0
    n_outflow_faces: int = 0
    inlet_flux: float = 0.0
    iterations: int = 0
    relative_residual: float = 0.0
    max_imbalance: float = 0.0
    seconds: float = 0.0


@dataclass
class FaceVelocities:
    """Normal velocity [m/s] on the cell faces.

    ``x[i, j, k]`` is on the face between cells ``(i-1, j, k)`` and ``(i, j, k)``, shape
    ``(nx+1, ny, nz)`` (likewise ``y``: ``(nx, ny+1, nz)``, ``z``: ``(nx, ny, nz+1)``), positive
    along the axis.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray

    def axis(self, a: int) -> np.ndarray:
        return (self.x, self.y, self.z)[a]


def require_inlet_and_outlet(occupancy: np.ndarray, where: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    """The inlet and outlet masks of ``occupancy``, or a one-line :class:`ConfigError`
    (``where``: ``what``: ...) when there is no inlet cell or no outlet cell: a wind made
    from inflows (the potential flow, the CFD case) needs both."""
    inlet, outlet = occupancy == INLET, occupancy == OUTLET
    if not inlet.any():
        raise ConfigError(f"{where}: {what} needs inlet cells, but the environment has none "
                          f"(label a door or model as inlet)")
    if not outlet.any():
        raise ConfigError(f"{where}: {what}: the environment has inlet cells but no outlet cells, so the "
                          f"air has nowhere to go (add an outlet door or open face)")
    return inlet, outlet


def _boundary_face_masks(region: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each axis: (low, high) masks of region cells whose low/high face is on the boundary."""
    out = []
    for a in range(3):
        low = np.zeros_like(region)
        high = np.zeros_like(region)
        sl_lo = [slice(None)] * 3
        sl_hi = [slice(None)] * 3
        sl_lo[a] = 0
        sl_hi[a] = -1
        low[tuple(sl_lo)] = region[tuple(sl_lo)]
        high[tuple(sl_hi)] = region[tuple(sl_hi)]
        out.append((low, high))
    return out


def _obstacle_face_masks(region: np.ndarray, solid: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each axis: (low, high) masks of region cells whose low/high neighbour is solid."""
    out = []
    for a in range(3):
        low = np.zeros_like(region)
        high = np.zeros_like(region)
        n = region.shape[a]
        lo_cells = [slice(None)] * 3
        lo_nb = [slice(None)] * 3
        lo_cells[a] = slice(1, n)
        lo_nb[a] = slice(0, n - 1)
        low[tuple(lo_cells)] = region[tuple(lo_cells)] & solid[tuple(lo_nb)]
        high[tuple(lo_nb)] = region[tuple(lo_nb)] & solid[tuple(lo_cells)]
        out.append((low, high))
    return out


def _opens_inward(label: np.ndarray, open_cells: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each axis: (plus, minus) masks of cells from which, walking along +axis (-axis)
    through cells of ``label``, the first other cell exists and is open.

    A face of an inlet/outlet region is an opening only if air can pass from it into the
    rest of the domain straight through the region: that keeps the door jambs and the side
    edges of an inlet layer spanning a whole face of the box as walls.
    """
    out = []
    for a in range(3):
        lab = np.moveaxis(label, a, 0)
        opn = np.moveaxis(open_cells, a, 0)
        n = lab.shape[0]
        plus = np.zeros_like(lab)
        minus = np.zeros_like(lab)
        for i in range(n - 2, -1, -1):
            plus[i] = np.where(lab[i + 1], plus[i + 1], opn[i + 1])
        for i in range(1, n):
            minus[i] = np.where(lab[i - 1], minus[i - 1], opn[i - 1])
        out.append((np.moveaxis(plus, 0, a), np.moveaxis(minus, 0, a)))
    return out


def _filter_inward(faces, label: np.ndarray, open_cells: np.ndarray):
    """Keep low faces whose +axis ray opens, high faces whose -axis ray opens."""
    rays = _opens_inward(label, open_cells)
    return [(lo & rays[a][0], hi & rays[a][1]) for a, (lo, hi) in enumerate(faces)]


def _touches_boundary(mask: np.ndarray) -> bool:
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()
                or mask[:, :, 0].any() or mask[:, :, -1].any())


def solve_potential_flow(occupancy: np.ndarray, cell_size: float, inlet_speed: float,
                         where: str = "wind", rtol: float = 1e-7, maxiter: int | None = None,
                         progress=None) -> tuple[np.ndarray, FlowStats, FaceVelocities]:
    """Steady potential flow from inlet to outlet cells.

    Parameters
    ----------
    occupancy : (nx, ny, nz) uint8
        Labels (0 free, 1 obstacle, 2 outlet, 3 inlet).
    cell_size : float
        Cell edge h [m].
    inlet_speed : float
        Inflow speed normal to the inlet faces [m/s], > 0.
    where : str
        Prefix of error messages (the scenario file and key).
    rtol : float
        Relative residual at which conjugate gradients stop.
    maxiter : int or None
        Iteration cap (default ``1000 * n_unknowns**(1/3)``).
    progress : callable(iteration, maxiter) or None
        Called every 20 iterations.

    Returns
    -------
    velocity : (nx, ny, nz, 3) float32
        Cell-centre air velocity [m/s]; zero in obstacle cells.
    stats : FlowStats
    faces : FaceVelocities
        Face-normal velocities [m/s] (exact mass balance).

    Raises
    ------
    PlumebenchError
        No inlet cells, inlet cells but no outlet cells, an inlet region not connected to
        any outlet, an inlet whose inflow face cannot be determined, or no convergence.
    """
    t0 = time.perf_counter()
    occ = np.asarray(occupancy)
    h = float(cell_size)
    shape = occ.shape
    solid = occ == OBSTACLE
    inlet, outlet = require_inlet_and_outlet(occ, where, "steady wind")

    # Outlet regions: phi = 0 on their opening boundary faces; without such faces -> sink cells.
    open_cells = ~solid
    outflow = _filter_inward(_boundary_face_masks(outlet), outlet, open_cells)
    has_outflow_face = np.zeros(shape, dtype=bool)
    for lo, hi in outflow:
        has_outflow_face |= lo | hi
    out_labels, n_out = ndimage.label(outlet, structure=_SIX)
    sink = np.zeros(shape, dtype=bool)
    open_outlet = np.zeros(shape, dtype=bool)
    for lab in range(1, n_out + 1):
        region = out_labels == lab
        (open_outlet if has_outflow_face[region].any() else sink)[region] = True
    dirichlet_faces = [(lo & open_outlet, hi & open_outlet) for lo, hi in outflow]

    # Inlet regions: inflow through their boundary faces, else through faces touching solids.
    in_labels, n_in = ndimage.label(inlet, structure=_SIX)
    inflow_faces = [(np.zeros(shape, bool), np.zeros(shape, bool)) for _ in range(3)]
    for lab in range(1, n_in + 1):
        region = in_labels == lab
        faces = _boundary_face_masks(region) if _touches_boundary(region) else _obstacle_face_masks(region, solid)
        faces = _filter_inward(faces, inlet, open_cells)
        if not any(lo.any() or hi.any() for lo, hi in faces):
            i, j, k = np.argwhere(region)[0]
            raise PlumebenchError(f"{where}: inlet region at cell ({i}, {j}, {k}) has no face on the domain "
                                  f"boundary or on an obstacle that opens into the domain, so its inflow "
                                  f"face is undefined")
        for a in range(3):
            inflow_faces[a][0][faces[a][0]] = True
            inflow_faces[a][1][faces[a][1]] = True
    n_inflow = int(sum(lo.sum() + hi.sum() for lo, hi in inflow_faces))

    # Unknowns: open non-sink cells in components that receive inflow (the others stay at rest).
    candidates = ~solid & ~sink
    comp, n_comp = ndimage.label(candidates, structure=_SIX)
    inflow_cells = np.zeros(shape, dtype=bool)
    for lo, hi in inflow_faces:
        inflow_cells |= lo | hi
    drain_cells = open_outlet.copy()
    if sink.any():
        drain_cells |= ndimage.binary_dilation(sink, structure=_SIX) & candidates
    fed = np.unique(comp[inflow_cells])
    drained = set(np.unique(comp[drain_cells]).tolist())
    for c in fed:
        if c not in drained:
            i, j, k = np.argwhere(inlet & (comp == c))[0]
            raise PlumebenchError(f"{where}: steady wind: the inlet at cell ({i}, {j}, {k}) is not connected "
                                  f"to any outlet through free cells")
    unknown = np.isin(comp, fed) & candidates
    n = int(unknown.sum())
    index = np.full(shape, -1, dtype=np.int64)
    index[unknown] = np.arange(n)

    # Assemble A phi = b (each equation divided by h): sum_n (phi_c - phi_n) + 2 phi_c per
    # boundary phi=0 face + phi_c per sink neighbour = inlet_speed * h per inflow face.
    diag = np.zeros(n)
    rows, cols = [], []
    b = np.zeros(n)
    for a in range(3):
        m = shape[a]
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a] = slice(0, m - 1)
        hi[a] = slice(1, m)
        ia, ib = index[tuple(lo)], index[tuple(hi)]
        both = (ia >= 0) & (ib >= 0)
        pa, pb = ia[both], ib[both]
        rows += [pa, pb]
        cols += [pb, pa]
        np.add.at(diag, pa, 1.0)
        np.add.at(diag, pb, 1.0)
        # Neighbours held at phi = 0 (sink cells).
        sa, sb = sink[tuple(lo)], sink[tuple(hi)]
        np.add.at(diag, ia[(ia >= 0) & sb], 1.0)
        np.add.at(diag, ib[(ib >= 0) & sa], 1.0)
        for face_mask in dirichlet_faces[a]:
            np.add.at(diag, index[face_mask & unknown], 2.0)
        for face_mask in inflow_faces[a]:
            np.add.at(b, index[face_mask & unknown], inlet_speed * h)
    rows_a = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    cols_a = np.concatenate(cols) if cols else np.zeros(0, np.int64)
    off = sp.csr_matrix((-np.ones(rows_a.size), (rows_a, cols_a)), shape=(n, n))
    A = (off + sp.diags(diag)).tocsr()

    if maxiter is None:
        maxiter = int(1000 * max(n, 1) ** (1 / 3))
    iters = [0]

    def count(_xk):
        iters[0] += 1
        if progress is not None and iters[0] % 20 == 0:
            progress(iters[0], maxiter)

    # Multigrid-preconditioned CG (30-50 iterations on the 10 x 6 room); plain Jacobi-CG
    # (hundreds of iterations, same answer) if the multigrid set-up or iteration fails.
    phi_u, info = None, 1
    if n > 0:
        try:
            preconditioner = AggregationMultigrid(A, np.argwhere(unknown))
            phi_u, info = cg(A, b, rtol=rtol, maxiter=min(maxiter, 500), M=preconditioner.operator(),
                             callback=count)
        except (RuntimeError, ValueError, MemoryError):
            info = 1
        if info != 0:
            iters[0] = 0
            phi_u, info = cg(A, b, rtol=rtol, maxiter=maxiter, M=sp.diags(1.0 / diag), callback=count)
    else:
        phi_u = np.zeros(0)
        info = 0
    residual = float(np.linalg.norm(b - A @ phi_u) / max(np.linalg.norm(b), 1e-300))
    if info != 0 and residual > 1e3 * rtol:
        raise PlumebenchError(f"{where}: steady wind: the flow solver did not converge in {iters[0]} "
                              f"iterations (relative residual {residual:.2e})")
    phi = np.zeros(shape)
    phi[unknown] = phi_u

    faces = _face_velocities(phi, h, unknown, sink, open_outlet, dirichlet_faces, inflow_faces,
                             inlet_speed)
    velocity = np.zeros(shape + (3,), dtype=np.float32)
    for a in range(3):
        f = faces.axis(a)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a] = slice(0, shape[a])
        hi[a] = slice(1, shape[a] + 1)
        velocity[..., a] = 0.5 * (f[tuple(lo)] + f[tuple(hi)])
    velocity[solid] = 0.0

    net = _net_outflow(faces, h)
    stats = FlowStats(n_unknowns=n, n_inflow_faces=n_inflow,
                      n_outflow_faces=int(sum(lo.sum() + hi.sum() for lo, hi in dirichlet_faces)),
                      inlet_flux=inlet_speed * h * h * n_inflow, iterations=iters[0],
                      relative_residual=residual, max_imbalance=float(np.abs(net[unknown]).max()) if n else 0.0,
                      seconds=time.perf_counter() - t0)
    return velocity, stats, faces


class AggregationMultigrid:
    """A symmetric V-cycle preconditioner for the voxel Laplacian (aggregation multigrid).

    Each level merges 2 x 2 x 2 blocks of cells (piecewise-constant prolongation ``P``,
    Galerkin coarse operator ``P^T A P``, so obstacles and openings carry over to the coarse
    grids exactly); damped Jacobi smoothing before and after the coarse correction; a sparse
    LU solve on the coarsest level.  The coarse correction is scaled by ``alpha`` because
    piecewise-constant aggregation makes coarse operators about twice too stiff; the cycle
    stays symmetric and positive definite, as conjugate gradients need.

    Parameters
    ----------
    A : (n, n) sparse SPD matrix
    coords : (n, 3) int
        Grid index (i, j, k) of each unknown.
    coarsest : int
        Stop coarsening below this many unknowns.
    """

    def __init__(self, A, coords: np.ndarray, coarsest: int = 2000, smoothing_steps: int = 2,
                 omega: float = 0.67, alpha: float = 1.5):
        self.nu, self.omega, self.alpha = smoothing_steps, omega, alpha
        self.levels = []
        self.n = A.shape[0]
        A = A.tocsr()
        coords = np.asarray(coords, dtype=np.int64)
        while A.shape[0] > coarsest:
            half = coords // 2
            dims = half.max(axis=0) + 1
            keys, inverse = np.unique(np.ravel_multi_index(tuple(half.T), dims), return_inverse=True)
            parent = np.stack(np.unravel_index(keys, dims), axis=1)
            inverse = inverse.reshape(-1)
            if parent.shape[0] >= A.shape[0]:
                break
            P = sp.csr_matrix((np.ones(A.shape[0]), (np.arange(A.shape[0]), inverse)),
                              shape=(A.shape[0], parent.shape[0]))
            self.levels.append((A, P, 1.0 / A.diagonal()))
            A, coords = (P.T @ A @ P).tocsr(), parent
        self.coarse_solve = splu(A.tocsc()).solve

    def apply(self, b: np.ndarray, level: int = 0) -> np.ndarray:
        """One V-cycle for ``A x = b`` from ``x = 0``."""
        if level == len(self.levels):
            return self.coarse_solve(b)
        A, P, dinv = self.levels[level]
        x = self.omega * dinv * b
        for _ in range(self.nu - 1):
            x += self.omega * dinv * (b - A @ x)
        x += self.alpha * (P @ self.apply(P.T @ (b - A @ x), level + 1))
        for _ in range(self.nu):
            x += self.omega * dinv * (b - A @ x)
        return x

    def operator(self) -> LinearOperator:
        """The cycle as a scipy LinearOperator (the ``M`` of ``scipy.sparse.linalg.cg``)."""
        return LinearOperator((self.n, self.n), matvec=self.apply, dtype=np.float64)


def _face_velocities(phi, h, unknown, sink, open_outlet, dirichlet_faces, inflow_faces, inlet_speed):
    shape = phi.shape
    conducting = unknown | sink  # cells whose potential is defined (sinks at 0)
    out = []
    for a in range(3):
        fshape = list(shape)
        fshape[a] += 1
        f = np.zeros(fshape)
        m = shape[a]
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a] = slice(0, m - 1)
        hi[a] = slice(1, m)
        inner = [slice(None)] * 3
        inner[a] = slice(1, m)
        pair = conducting[tuple(lo)] & conducting[tuple(hi)] & (unknown[tuple(lo)] | unknown[tuple(hi)])
        grad = (phi[tuple(hi)] - phi[tuple(lo)]) / h
        f[tuple(inner)] = np.where(pair, -grad, 0.0)
        # Boundary faces: face 0 (low side of cell 0) and face m (high side of cell m-1).
        first = [slice(None)] * 3
        last = [slice(None)] * 3
        first[a] = 0
        last[a] = m
        cell_first = [slice(None)] * 3
        cell_last = [slice(None)] * 3
        cell_first[a] = 0
        cell_last[a] = m - 1
        d_lo, d_hi = dirichlet_faces[a]
        f_first = f[tuple(first)]
        f_last = f[tuple(last)]
        # phi = 0 on the face, h/2 from the centre: u = -(phi_c - 0) / (h/2) at the low face.
        f_first[:] = np.where(d_lo[tuple(cell_first)] & unknown[tuple(cell_first)],
                              -2.0 * phi[tuple(cell_first)] / h, f_first)
        f_last[:] = np.where(d_hi[tuple(cell_last)] & unknown[tuple(cell_last)],
                             2.0 * phi[tuple(cell_last)] / h, f_last)
        f[tuple(first)] = f_first
        f[tuple(last)] = f_last
        # Inflow faces: +inlet_speed into the cell.  Low face of cell c is face index c.
        in_lo, in_hi = inflow_faces[a]
        in_lo = in_lo & unknown
        in_hi = in_hi & unknown
        idx_lo = np.nonzero(in_lo)
        f[idx_lo] = inlet_speed
        idx_hi = list(np.nonzero(in_hi))
        idx_hi[a] = idx_hi[a] + 1
        f[tuple(idx_hi)] = -inlet_speed
        out.append(f)
    return FaceVelocities(*out)


def _net_outflow(faces: FaceVelocities, h: float) -> np.ndarray:
    """Net volume outflow [m^3/s] of every cell from the face velocities."""
    area = h * h
    return area * (np.diff(faces.x, axis=0) + np.diff(faces.y, axis=1) + np.diff(faces.z, axis=2))


def cross_section_flux(faces: FaceVelocities, h: float, axis: int = 0) -> np.ndarray:
    """Volume flux [m^3/s] through every face plane normal to ``axis`` (positive along it).

    Returns an array of length ``n_axis + 1``: entry ``i`` is the plane between cells ``i-1``
    and ``i`` (0 and n are the domain boundaries).
    """
    f = faces.axis(axis)
    other = tuple(a for a in range(3) if a != axis)
    return f.sum(axis=other) * h * h
