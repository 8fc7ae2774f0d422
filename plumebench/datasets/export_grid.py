"""``plumebench export-grid``: filament snapshots -> concentration grids [ppm].

For consumers that want arrays (plume-navigation gyms and the like).  Each snapshot's
filaments are summed at the cell centres (``--volume``: shape ``(n, n_gas, nx, ny, nz)``)
or at the cell centres' x, y on the plane z = ``height`` (``(n, n_gas, nx, ny)``):
``C = sum_i c0 (sigma0 / sigma_i)^3 exp(-r^2 / (2 sigma_i^2))`` over filaments within
``cutoff_sigmas`` sigma (no obstacle line-of-sight test; obstacle cells are 0).

The kernel is stage 2's ``concentration.concentration_on_grid`` / ``concentration_on_slice``
(numba); a plain numpy fallback (:func:`numpy_concentration`) is used when that module
cannot be imported.

Outputs: ``.npy`` (the array only, float32, its size reserved first, then written in order) or
HDF5 (``/concentration`` with one chunk per snapshot, gzip, plus ``/time`` [s] and attrs
``units = "ppm"``, ``gases``, ``origin``, ``cell_size``, ``height`` or ``volume``, ``source``,
``source_sha256``).
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

import numpy as np

from plumebench.errors import PlumebenchError
from plumebench.formats.grid import OBSTACLE, Grid


def numpy_concentration(filaments: np.ndarray, c0: np.ndarray, sigma0: np.ndarray, gas: np.ndarray,
                        n_gas: int, grid: Grid, height: float | None, cutoff_sigmas: float) -> np.ndarray:
    """Fallback kernel: (n_gas, nx, ny, nz) or, with ``height`` [m], (n_gas, nx, ny) [ppm]."""
    shape = tuple(grid.shape) if height is None else tuple(grid.shape[:2])
    out = np.zeros((n_gas,) + shape, dtype=np.float64)
    axes = [grid.cell_centers(a) for a in range(3)]
    if height is not None:
        axes[2] = np.array([float(height)])
    for x, y, z, s, src in np.asarray(filaments, dtype=np.float64):
        k = int(src)
        r = cutoff_sigmas * s
        sl = [slice(int(np.searchsorted(ax, c - r)), int(np.searchsorted(ax, c + r, side="right")))
              for ax, c in zip(axes, (x, y, z))]
        if any(q.start >= q.stop for q in sl):
            continue
        dx, dy, dz = (axes[a][sl[a]] - c for a, c in zip(range(3), (x, y, z)))
        r2 = dx[:, None, None] ** 2 + dy[None, :, None] ** 2 + dz[None, None, :] ** 2
        val = c0[k] * (sigma0[k] / s) ** 3 * np.exp(-r2 / (2 * s * s)) * (r2 <= r * r)
        if height is None:
            out[gas[k], sl[0], sl[1], sl[2]] += val
        else:
            out[gas[k], sl[0], sl[1]] += val[:, :, 0]
    return out


@contextlib.contextmanager
def open_npy_output(path: Path, shape: tuple[int, ...]):
    """An open ``.npy`` file (float32, C order) with its header written and the full size
    reserved (``posix_fallocate``), to which the caller writes the array's bytes in order.

    Reserving first makes a full disk fail at once with ENOSPC (one line, no partial file
    left: :func:`plumebench.fileio.atomic_output`); a memory map would instead die of
    SIGBUS on the first page the disk cannot hold.
    """
    header = {"descr": np.lib.format.dtype_to_descr(np.dtype("<f4")), "fortran_order": False,
              "shape": tuple(int(n) for n in shape)}
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, header)
        total = fh.tell() + 4 * int(np.prod(shape, dtype=np.int64))
        if hasattr(os, "posix_fallocate") and total > 0:
            try:
                os.posix_fallocate(fh.fileno(), 0, total)
            except OSError as exc:
                if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL):  # not all file systems can
                    raise
        yield fh


def _kernel():
    try:
        from plumebench.stage2_dispersion import concentration as kernels
        return kernels.concentration_on_grid, kernels.concentration_on_slice, "stage2 concentration kernels (numba)"
    except (ImportError, AttributeError):
        return None, None, "numpy fallback"


def export_grid(plume_path: str | Path, out: str | Path, height: float | None = None, volume: bool = False,
                cutoff_sigmas: float = 3.0, snapshots: slice | None = None, force: bool = False,
                progress: bool = True) -> dict:
    """Write the concentration grids of a plume file.

    Parameters
    ----------
    plume_path : path
        ``plume.h5``.
    out : path
        ``.npy`` or ``.h5``/``.hdf5`` output (atomic; ``force`` to overwrite).
    height : float, optional
        Height [m] of the horizontal slice (exactly one of ``height`` / ``volume``).
    volume : bool
        Export the whole 3-D grid.
    cutoff_sigmas : float
        Filaments farther than this many sigma are ignored.
    snapshots : slice, optional
        Which snapshots (default all).

    Returns
    -------
    dict with ``shape``, ``kernel``, ``path``.
    """
    from plumebench.fileio import atomic_output, sha256_file
    from plumebench.progress import Progress
    from plumebench.formats.plumefile import PlumeFile
    from plumebench.write_errors import h5_output

    if (height is None) == (not volume):
        raise PlumebenchError("export-grid: give exactly one of --height Z or --volume")
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".npy", ".h5", ".hdf5"):
        raise PlumebenchError(f"{out}: output must end in .npy, .h5 or .hdf5")
    grid_fn, slice_fn, kernel_name = _kernel()
    with PlumeFile.open(plume_path) as plume:
        grid, occ = plume.grid, plume.occupancy
        if height is not None and not grid.origin[2] <= height < grid.upper[2]:
            raise PlumebenchError(f"--height {height} m is outside the grid's z range "
                                  f"[{grid.origin[2]:g}, {grid.upper[2]:g}) m")
        index = np.arange(plume.n_snapshots)[snapshots or slice(None)]
        c0 = np.asarray(plume.sources["c0_ppm"], dtype=np.float64)
        sigma0 = np.asarray(plume.sources["sigma0"], dtype=np.float64)
        gas = np.asarray(plume.sources["gas_index"], dtype=np.int64)
        n_gas = max(len(plume.gases), int(gas.max()) + 1 if len(gas) else 1)
        spatial = tuple(grid.shape) if volume else tuple(grid.shape[:2])
        shape = (len(index), n_gas) + spatial
        if volume:
            solid = occ == OBSTACLE
        else:
            k = int(np.clip(np.floor((height - grid.origin[2]) / grid.cell_size), 0, grid.shape[2] - 1))
            solid = occ[:, :, k] == OBSTACLE

        def compute(fil: np.ndarray) -> np.ndarray:
            if grid_fn is not None:
                if volume:
                    res = grid_fn(fil, c0, sigma0, grid, cutoff_sigmas, source_gas=gas)
                else:
                    res = slice_fn(fil, c0, sigma0, grid, float(height), cutoff_sigmas, source_gas=gas)
                res = np.asarray(res, dtype=np.float32)
                if res.shape[0] < n_gas:
                    res = np.concatenate([res, np.zeros((n_gas - res.shape[0],) + spatial, np.float32)])
            else:
                res = numpy_concentration(fil, c0, sigma0, gas, n_gas, grid, height, cutoff_sigmas)
                res = res.astype(np.float32)
            res[:, solid] = 0.0
            return res

        bar = Progress("export-grid", len(index), "snapshots", enabled=progress)
        with atomic_output(out, force=force) as tmp:
            if suffix == ".npy":
                with open_npy_output(tmp, shape) as fh:
                    for j, i in enumerate(index):
                        fh.write(np.ascontiguousarray(compute(plume.snapshot(int(i))), dtype="<f4").tobytes())
                        bar.update(j + 1)
            else:
                with h5_output(tmp) as fh:  # a failed write must not crash HDF5 at exit
                    ds = fh.create_dataset("concentration", shape=shape, dtype="f4",
                                           chunks=(1,) + shape[1:] if len(index) else None,
                                           compression="gzip", compression_opts=4, shuffle=True)
                    for j, i in enumerate(index):
                        ds[j] = compute(plume.snapshot(int(i)))
                        bar.update(j + 1)
                    fh.create_dataset("time", data=plume.times[index])
                    fh.attrs["units"] = "ppm"
                    fh.attrs["axes"] = "snapshot, gas, x, y" + (", z" if volume else "")
                    fh.attrs["gases"] = ",".join(plume.gases)
                    fh.attrs["origin"] = np.asarray(grid.origin)
                    fh.attrs["cell_size"] = grid.cell_size
                    fh.attrs["cutoff_sigmas"] = float(cutoff_sigmas)
                    fh.attrs["kernel"] = kernel_name
                    if volume:
                        fh.attrs["volume"] = 1
                    else:
                        fh.attrs["height"] = float(height)
                    fh.attrs["source"] = str(plume_path)
                    fh.attrs["source_sha256"] = sha256_file(plume_path)
        bar.close()
    return {"path": str(out), "shape": list(shape), "kernel": kernel_name}
