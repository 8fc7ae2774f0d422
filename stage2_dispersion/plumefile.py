"""The ``plume.h5`` file: filament snapshots of a dispersion run (DESIGN.md "Stage 2").

Layout (format ``plumebench.plume``, version :data:`FORMAT_VERSION`):

- root attrs: ``format``, ``format_version``, ``created_by``, ``seed``, ``wind_sha256``,
  ``parameters`` (JSON of every model/time parameter), ``scenario`` (TOML text),
  ``gases`` (JSON list of gas names; a source's ``gas_index`` points into it),
  ``stationary_window`` ``[t0, t1]`` [s] (the part of the run a player may loop over),
  ``complete`` (1 when the run finished; 0 in a resumable checkpoint);
- ``/grid`` and ``/wind``: the wind file's groups, unchanged (layout in
  :mod:`plumebench.stage1_wind.windfile`), so a plume file plays on its own;
- ``/sources``: compound table, one row per source: ``name``, ``gas``, ``gas_index``,
  ``shape``, ``position`` (3,) [m], ``radius`` [m], ``size`` (3,) [m], ``rate`` [1/s],
  ``c0_ppm`` [ppm], ``sigma0`` [m], ``start``/``stop`` [s], ``moles_per_filament`` [mol];
- ``/snapshots/time`` float64 (n,) [s];
  ``/snapshots/offsets`` int64 (n+1,): snapshot s holds rows ``offsets[s]:offsets[s+1]`` of
  ``/snapshots/filaments`` float32 (total, 5) = x, y, z [m], sigma [m], source index;
  ``/snapshots/released`` and ``/snapshots/removed`` float64 (n, n_sources): cumulative
  moles released and removed (outlets, domain exit) up to each snapshot;
- optional ``/concentration`` float32 ``(n, n_gas, nx, ny, nz)`` (``volume``) or
  ``(n, n_gas, nx, ny)`` (``slice``, attr ``height`` [m]) [ppm], one chunk per snapshot.

Filament concentration (Farrell et al. 2002):
``C_i(x) = c0_ppm * (sigma0 / sigma_i)^3 * exp(-r^2 / (2 sigma_i^2))`` [ppm].
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from plumebench.errors import FileFormatError
from plumebench.fileio import open_our_h5
from plumebench.stage1_wind.grid import Grid
from plumebench.stage1_wind.windfile import read_grid_group, read_wind_group

FORMAT = "plumebench.plume"
FORMAT_VERSION = 1
FILAMENT_COLUMNS = ("x", "y", "z", "sigma", "source")

SOURCE_DTYPE = np.dtype([
    ("name", "S64"), ("gas", "S32"), ("gas_index", "<i4"), ("shape", "S16"),
    ("position", "<f8", (3,)), ("radius", "<f8"), ("size", "<f8", (3,)), ("rate", "<f8"),
    ("c0_ppm", "<f8"), ("sigma0", "<f8"), ("start", "<f8"), ("stop", "<f8"),
    ("moles_per_filament", "<f8"),
])


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


@dataclass
class PlumeFile:
    """Read access to a ``plume.h5``; snapshots are read lazily.

    Use as a context manager or call :meth:`close`.  Open one per process (h5py objects
    cannot be pickled; pass paths to workers).

    Attributes
    ----------
    path : Path
    grid : Grid
    occupancy : (nx, ny, nz) uint8
    wind_velocity : (n_frames, nx, ny, nz, 3) float32 [m/s]
    wind_frame_interval : float [s]
    wind_loop : (int, int) or None
    times : (n,) float64 [s]
    offsets : (n + 1,) int64
    sources : structured array of SOURCE_DTYPE
    gases : list of str
    parameters : dict
    stationary_window : (float, float) [s]
    attrs : dict of root attributes
    """

    path: Path
    fh: h5py.File
    grid: Grid
    occupancy: np.ndarray
    wind_velocity: np.ndarray
    wind_frame_interval: float
    wind_loop: tuple[int, int] | None
    times: np.ndarray
    offsets: np.ndarray
    sources: np.ndarray
    gases: list[str]
    parameters: dict
    stationary_window: tuple[float, float]
    attrs: dict

    @classmethod
    def open(cls, path: str | Path, cache_bytes: int = 64 << 20) -> "PlumeFile":
        """Open and check a plume file (FileFormatError for missing/foreign/newer files)."""
        path = Path(path)
        where = str(path)
        fh = open_our_h5(path, FORMAT, FORMAT_VERSION)
        try:
            fh.close()
            fh = h5py.File(path, "r", locking=False, rdcc_nbytes=cache_bytes)
            grid, occ = read_grid_group(fh, where)
            vel, interval, loop, _ = read_wind_group(fh, where)
            try:
                snaps = fh["snapshots"]
                times = snaps["time"][...]
                offsets = snaps["offsets"][...]
                sources = fh["sources"][...]
                _ = snaps["filaments"]
            except KeyError as exc:
                raise FileFormatError(f"{where}: missing dataset ({exc.args[0] if exc.args else '?'})") from None
            if offsets.shape != (times.shape[0] + 1,):
                raise FileFormatError(f"{where}: /snapshots/offsets has {offsets.shape[0]} entries for "
                                      f"{times.shape[0]} snapshots")
            attrs = {k: (_text(v) if isinstance(v, (bytes, str)) else v) for k, v in fh.attrs.items()}
            gases = json.loads(attrs.get("gases", "[]"))
            parameters = json.loads(attrs.get("parameters", "{}"))
            window = attrs.get("stationary_window")
            if window is None or len(times) == 0:
                window = (float(times[0]) if len(times) else 0.0, float(times[-1]) if len(times) else 0.0)
            return cls(path, fh, grid, occ, vel, interval, loop, times, offsets, sources, gases,
                       parameters, (float(window[0]), float(window[1])), attrs)
        except BaseException:
            fh.close()
            raise

    @property
    def n_snapshots(self) -> int:
        return int(self.times.shape[0])

    def snapshot(self, index: int) -> np.ndarray:
        """Filaments of snapshot ``index``: float32 (m, 5) = x, y, z, sigma, source."""
        lo, hi = int(self.offsets[index]), int(self.offsets[index + 1])
        return self.fh["snapshots/filaments"][lo:hi]

    def source_table(self, name: str) -> np.ndarray:
        """One column of the sources table as a plain array (strings decoded)."""
        col = self.sources[name]
        if col.dtype.kind == "S":
            return np.array([c.decode() for c in col])
        return col

    def close(self) -> None:
        self.fh.close()

    def __enter__(self) -> "PlumeFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def sources_array(rows: list[dict]) -> np.ndarray:
    """Build the ``/sources`` table from dicts with the SOURCE_DTYPE field names."""
    table = np.zeros(len(rows), dtype=SOURCE_DTYPE)
    for i, row in enumerate(rows):
        for key, value in row.items():
            table[key][i] = value.encode() if isinstance(value, str) else value
    return table


class PlumeWriter:
    """Streaming writer of a plume file: snapshots are appended one at a time, so memory
    stays bounded whatever the duration.  Write into a temporary path (see
    :func:`plumebench.fileio.atomic_output`) and rename when complete.

    Parameters
    ----------
    path : path
        File to create (normally the temporary sibling of the final output).
    grid, occupancy, wind_velocity, wind_frame_interval, wind_loop, wind_generator
        The wind file's contents, copied unchanged into ``/grid`` and ``/wind``.
    sources : structured array (SOURCE_DTYPE)
    gases : list of str
    attrs : dict
        Root attributes (seed, parameters as a dict -> JSON, scenario text, wind_sha256,
        stationary_window, ...).
    compression : str
        ``"gzip"`` (default; every HDF5 tool reads it) or ``"zstd"`` (needs hdf5plugin).
    chunk_rows : int
        Rows per chunk of ``/snapshots/filaments``.
    """

    def __init__(self, path: str | Path, grid: Grid, occupancy: np.ndarray, wind_velocity: np.ndarray,
                 wind_frame_interval: float, wind_loop: tuple[int, int] | None, sources: np.ndarray,
                 gases: list[str], attrs: dict[str, Any], wind_generator: str = "",
                 compression: str = "gzip", chunk_rows: int = 16384):
        from plumebench import __version__
        from plumebench.stage1_wind.windfile import write_grid_group, write_wind_group

        self.fh = h5py.File(path, "w")
        self.n_sources = len(sources)
        fh = self.fh
        fh.attrs["format"] = FORMAT
        fh.attrs["format_version"] = FORMAT_VERSION
        fh.attrs["created_by"] = f"plumebench {__version__}"
        fh.attrs["gases"] = json.dumps(list(gases))
        fh.attrs["complete"] = 0
        for key, value in attrs.items():
            fh.attrs[key] = json.dumps(value) if isinstance(value, dict) else value
        write_grid_group(fh, grid, occupancy)
        write_wind_group(fh, np.asarray(wind_velocity, dtype=np.float32), wind_frame_interval,
                         wind_loop, wind_generator)
        fh.create_dataset("sources", data=sources)
        snaps = fh.create_group("snapshots")
        self._filter = _compression_kwargs(compression)
        snaps.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(4096,))
        offsets = snaps.create_dataset("offsets", shape=(1,), maxshape=(None,), dtype="i8", chunks=(4096,))
        offsets[0] = 0
        snaps.create_dataset("filaments", shape=(0, len(FILAMENT_COLUMNS)), maxshape=(None, len(FILAMENT_COLUMNS)),
                             dtype="f4", chunks=(chunk_rows, len(FILAMENT_COLUMNS)), **self._filter)
        for name in ("released", "removed"):
            snaps.create_dataset(name, shape=(0, self.n_sources), maxshape=(None, self.n_sources),
                                 dtype="f8", chunks=(1024, max(self.n_sources, 1)))
        self.n_snapshots = 0
        self.n_rows = 0

    def append(self, time: float, filaments: np.ndarray, released: np.ndarray | None = None,
               removed: np.ndarray | None = None) -> None:
        """Append one snapshot: ``filaments`` (m, 5) float32 = x, y, z, sigma, source."""
        snaps = self.fh["snapshots"]
        fil = np.asarray(filaments, dtype=np.float32).reshape(-1, len(FILAMENT_COLUMNS))
        n, m = self.n_snapshots, fil.shape[0]
        snaps["time"].resize((n + 1,))
        snaps["time"][n] = time
        if m:
            snaps["filaments"].resize((self.n_rows + m, len(FILAMENT_COLUMNS)))
            snaps["filaments"][self.n_rows:self.n_rows + m] = fil
        self.n_rows += m
        snaps["offsets"].resize((n + 2,))
        snaps["offsets"][n + 1] = self.n_rows
        for name, value in (("released", released), ("removed", removed)):
            snaps[name].resize((n + 1, self.n_sources))
            snaps[name][n] = np.zeros(self.n_sources) if value is None else value
        self.n_snapshots += 1

    def finish(self, extra_attrs: dict[str, Any] | None = None) -> None:
        """Mark the file complete and close it."""
        for key, value in (extra_attrs or {}).items():
            self.fh.attrs[key] = json.dumps(value) if isinstance(value, dict) else value
        self.fh.attrs["complete"] = 1
        self.fh.close()

    def close(self) -> None:
        if self.fh.id.valid:
            self.fh.close()


def _compression_kwargs(compression: str) -> dict[str, Any]:
    if compression == "gzip":
        return {"compression": "gzip", "compression_opts": 4}
    if compression == "zstd":
        try:
            import hdf5plugin
        except ImportError:
            from plumebench.errors import PlumebenchError
            raise PlumebenchError("compression 'zstd' needs hdf5plugin (pip install plumebench[zstd])") from None
        return dict(hdf5plugin.Zstd(clevel=3))
    if compression == "none":
        return {}
    raise ValueError(f"unknown compression {compression!r} (gzip, zstd, none)")
