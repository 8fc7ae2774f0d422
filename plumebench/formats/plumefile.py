"""The ``plume.h5`` file: filament snapshots of a dispersion run (docs/design.md "plume.h5").

Reader and writer of one format in one module (~500 lines, on purpose): both follow the
layout below, and keeping them side by side keeps them from drifting apart.

Layout (format ``plumebench.plume``, version :data:`FORMAT_VERSION`):

- root attrs: ``format``, ``format_version``, ``created_by``, ``seed``, ``wind_sha256``,
  ``parameters`` (JSON of every model/time parameter), ``scenario`` (TOML text),
  ``gases`` (JSON list of gas names; a source's ``gas_index`` points into it),
  ``stationary_window`` ``[t0, t1]`` [s] (the part of the run a player may loop over),
  ``complete`` (1 when the run finished; 0 in a resumable checkpoint);
- ``/grid`` and ``/wind``: the wind file's groups, unchanged (layout in
  :mod:`plumebench.formats.windfile`), so a plume file plays on its own;
- ``/sources``: compound table, one row per source: ``name``, ``gas``, ``gas_index``,
  ``shape``, ``position`` (3,) [m], ``radius`` [m], ``size`` (3,) [m], ``rate`` [1/s],
  ``c0_ppm`` [ppm], ``sigma0`` [m], ``start``/``stop`` [s], ``moles_per_filament`` [mol];
- ``/snapshots/time`` float64 (n,) [s];
  ``/snapshots/offsets`` int64 (n+1,): snapshot s holds rows ``offsets[s]:offsets[s+1]`` of
  ``/snapshots/filaments`` float32 (total, 5) = x, y, z [m], sigma [m], source index;
  ``/snapshots/released`` and ``/snapshots/removed`` float64 (n, n_sources): cumulative
  moles released and removed (outlets, domain exit) up to each snapshot;
- optional ``/concentration`` float32 ``(n, n_gas, nx, ny, nz)`` (``volume``) or
  ``(n, n_gas, nx, ny)`` (``slice``, attr ``height`` [m]) [ppm], one chunk per snapshot
  (attrs ``kind``, ``units``, ``cutoff_sigmas``).

Filament concentration (Farrell et al. 2002):
``C_i(x) = c0_ppm * (sigma0 / sigma_i)^3 * exp(-r^2 / (2 sigma_i^2))`` [ppm].

The threaded compression is hand-written: h5py deflates chunks in the writing thread;
deflating full filament chunks in background threads and storing them with
``write_direct_chunk`` keeps the simulation stepping while zlib works.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from plumebench.errors import FileFormatError
from plumebench.sanity import check_all_dataset_sizes, require_finite
from plumebench.write_errors import abandon_h5

from .grid import Grid
from .hdf5 import open_our_h5
from .verify import check_content_checksum
from .windfile import read_grid_group, read_wind_group

FORMAT = "plumebench.plume"
FORMAT_VERSION = 1
FILAMENT_COLUMNS = ("x", "y", "z", "sigma", "source")
GZIP_LEVEL = 1  # deflate level of the gzip filter (1: 2x faster than 4, file 3 % larger)
_COMPRESS_THREADS = 2  # chunks deflated in the background (zlib releases the GIL)
_COMPRESS_NICE = 19  # their niceness: they only use CPU time the simulation leaves idle
_MAX_PENDING = 8  # full filament chunks compressing at once (bounds the memory held: ~2 MB each)
_RUNNING_WAIT_S = 0.02  # how long to wait for a chunk a compression thread is deflating [s]
_SMALL_ROWS = 512  # snapshots whose time/offsets/released/removed are buffered before a write
_TRACKED = ("snapshots/time", "snapshots/offsets", "snapshots/filaments", "snapshots/released",
            "snapshots/removed", "concentration")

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
    def open(cls, path: str | Path, cache_bytes: int = 64 << 20, verify_checksum: bool = True) -> "PlumeFile":
        """Open and check a plume file (FileFormatError for missing/foreign/newer/damaged
        files, NaN wind; with ``verify_checksum`` a content checksum mismatch warns, or
        fails in strict mode: :mod:`plumebench.sanity`).  Filaments are checked for NaN
        as each snapshot is read (:meth:`snapshot`)."""
        path = Path(path)
        where = str(path)
        fh = open_our_h5(path, FORMAT, FORMAT_VERSION)
        try:
            fh.close()
            fh = h5py.File(path, "r", locking=False, rdcc_nbytes=cache_bytes)
            check_all_dataset_sizes(fh, where)
            grid, occ = read_grid_group(fh, where)
            vel, interval, loop, _ = read_wind_group(fh, where)
            require_finite(vel, where, "/wind/velocity")
            if verify_checksum:
                check_content_checksum(fh, where)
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
        rows = self.fh["snapshots/filaments"][lo:hi]
        require_finite(rows, str(self.path), "/snapshots/filaments", row_offset=lo)
        return rows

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

    ``/snapshots/filaments`` is chunked by column (``(chunk_rows, 1)``, byte shuffle before
    the compressor), which compresses far better than row chunks, and rows are buffered so
    that each chunk is compressed once (at most ``chunk_rows`` rows are held in memory).
    With gzip, full chunks are shuffled and deflated by background threads (overlapping
    the simulation) and stored with ``write_direct_chunk``; the dataset keeps the standard
    shuffle + deflate filter pipeline, so every HDF5 tool reads it.  The writer keeps
    running SHA-256 digests of every appended dataset, so :meth:`finish` stamps the content
    checksum (:mod:`plumebench.formats.checksum`) without reading the snapshots back.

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
        ``"gzip"`` (default; every HDF5 tool reads it), ``"zstd"`` (needs hdf5plugin) or
        ``"none"``.
    chunk_rows : int
        Rows per chunk of ``/snapshots/filaments``.
    concentration : dict or None
        ``{"kind": "volume" | "slice", "n_gas": int, "height": float [m]}`` to create the
        optional ``/concentration`` dataset (then pass ``concentration=`` to :meth:`append`).
    """

    def __init__(self, path: str | Path, grid: Grid, occupancy: np.ndarray, wind_velocity: np.ndarray,
                 wind_frame_interval: float, wind_loop: tuple[int, int] | None, sources: np.ndarray,
                 gases: list[str], attrs: dict[str, Any], wind_generator: str = "",
                 compression: str = "gzip", chunk_rows: int = 65536,
                 concentration: dict[str, Any] | None = None):
        from plumebench import __version__
        from .windfile import write_grid_group, write_wind_group

        filt = _compression_kwargs(compression)
        self.fh = h5py.File(path, "w", rdcc_nbytes=0)  # no chunk cache: see plumebench.write_errors
        self.n_sources = len(sources)
        fh = self.fh
        fh.attrs["format"] = FORMAT
        fh.attrs["format_version"] = FORMAT_VERSION
        fh.attrs["created_by"] = f"plumebench {__version__}"
        fh.attrs["gases"] = json.dumps(list(gases))
        fh.attrs["complete"] = 0
        fh.attrs["compression"] = compression
        for key, value in attrs.items():
            fh.attrs[key] = json.dumps(value) if isinstance(value, dict) else value
        write_grid_group(fh, grid, occupancy)
        write_wind_group(fh, np.asarray(wind_velocity, dtype=np.float32), wind_frame_interval,
                         wind_loop, wind_generator)
        fh.create_dataset("sources", data=sources)
        snaps = fh.create_group("snapshots")
        snaps.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(4096,))
        offsets = snaps.create_dataset("offsets", shape=(1,), maxshape=(None,), dtype="i8", chunks=(4096,))
        offsets[0] = 0
        ncol = len(FILAMENT_COLUMNS)
        snaps.create_dataset("filaments", shape=(0, ncol), maxshape=(None, ncol), dtype="f4",
                             chunks=(chunk_rows, 1), shuffle=compression != "none", **filt)
        snaps["filaments"].attrs["columns"] = json.dumps(list(FILAMENT_COLUMNS))
        for name in ("released", "removed"):
            snaps.create_dataset(name, shape=(0, self.n_sources), maxshape=(None, self.n_sources),
                                 dtype="f8", chunks=(1024, max(self.n_sources, 1)))
        if concentration is not None:
            nx, ny, nz = grid.shape
            spatial = (nx, ny, nz) if concentration["kind"] == "volume" else (nx, ny)
            n_gas = int(concentration["n_gas"])
            ds = fh.create_dataset("concentration", shape=(0, n_gas) + spatial,
                                   maxshape=(None, n_gas) + spatial, dtype="f4",
                                   chunks=(1, n_gas) + spatial, **filt)
            ds.attrs["kind"] = concentration["kind"]
            ds.attrs["units"] = "ppm"
            if concentration["kind"] == "slice":
                ds.attrs["height"] = float(concentration["height"])
            if "cutoff_sigmas" in concentration:
                ds.attrs["cutoff_sigmas"] = float(concentration["cutoff_sigmas"])
        self.n_snapshots = 0
        self.n_rows = 0
        self._init_buffer(chunk_rows, 0)
        self._digests["snapshots/offsets"].update(np.zeros(1, dtype=np.int64))

    def _init_buffer(self, chunk_rows: int, n_rows: int) -> None:
        # Rows [_aligned, n_rows) live in _buf; everything before is in the file in full chunks.
        # Dataset handles are looked up once (h5py lookups cost ~0.1 ms each).
        self._ds = {name: self.fh["snapshots"][name] for name in ("time", "offsets", "filaments", "released", "removed")}
        self._conc = self.fh["concentration"] if "concentration" in self.fh else None
        from .checksum import DatasetDigest
        self._digests = {name: DatasetDigest() for name in _TRACKED if name in self.fh}
        fil = self._ds["filaments"]
        # Background deflate only for the plain gzip pipeline (shuffle, deflate) it reproduces.
        self._direct = (fil.compression == "gzip" and fil.shuffle and not fil.fletcher32
                        and fil.scaleoffset is None and fil.dtype.itemsize == 4)
        self._gzip_level = int(fil.compression_opts) if self._direct else 0
        self._pool = (ThreadPoolExecutor(_COMPRESS_THREADS, initializer=_lower_thread_priority)
                      if self._direct else None)
        self._pending: deque = deque()
        self._small: list = []  # (time, offset, released, removed) not yet written
        self.chunk_rows = chunk_rows
        self._buf = np.zeros((chunk_rows, len(FILAMENT_COLUMNS)), dtype=np.float32)
        self._aligned = (n_rows // chunk_rows) * chunk_rows
        self.n_rows = n_rows
        tail = n_rows - self._aligned
        if tail:
            self._buf[:tail] = self.fh["snapshots/filaments"][self._aligned:n_rows]

    @classmethod
    def reopen(cls, path: str | Path, n_snapshots: int) -> "PlumeWriter":
        """Reopen a partial file written by this class to continue appending after its first
        ``n_snapshots`` snapshots (later ones, if any, are cut off: resume support)."""
        self = cls.__new__(cls)
        self.fh = h5py.File(path, "r+", rdcc_nbytes=0)
        try:
            snaps = self.fh["snapshots"]
            self.n_sources = int(self.fh["sources"].shape[0])
            have = int(snaps["time"].shape[0])
            if have < n_snapshots:
                raise FileFormatError(f"{path}: partial file holds {have} snapshots, "
                                      f"its checkpoint expects {n_snapshots}")
            rows = int(snaps["offsets"][n_snapshots])
            fil = snaps["filaments"]
            if fil.shape[0] < rows:
                raise FileFormatError(f"{path}: partial file holds {fil.shape[0]} filament rows, "
                                      f"its checkpoint expects {rows}")
            snaps["time"].resize((n_snapshots,))
            snaps["offsets"].resize((n_snapshots + 1,))
            for name in ("released", "removed"):
                snaps[name].resize((n_snapshots, self.n_sources))
            if "concentration" in self.fh:
                ds = self.fh["concentration"]
                ds.resize((n_snapshots,) + ds.shape[1:])
            self.n_snapshots = n_snapshots
            fil.resize((rows, len(FILAMENT_COLUMNS)))
            self._init_buffer(int(fil.chunks[0]), rows)
            from .checksum import DatasetDigest
            for name in self._digests:  # hash states cannot be saved: re-hash the kept content
                self._digests[name] = DatasetDigest.of_dataset(self.fh[name])
        except BaseException:
            self.fh.close()
            raise
        return self

    def _write_rows(self, rows: np.ndarray) -> None:
        fil = self._ds["filaments"]
        cr = self.chunk_rows
        done = 0
        while done < len(rows):
            tail = self.n_rows - self._aligned
            take = min(cr - tail, len(rows) - done)
            self._buf[tail:tail + take] = rows[done:done + take]
            done += take
            self.n_rows += take
            if self.n_rows - self._aligned == cr:  # a full chunk: compress it once
                fil.resize((self._aligned + cr, fil.shape[1]))
                if self._direct:
                    block = self._buf.copy()
                    self._pending.append((self._aligned, block, self._pool.submit(_deflate_columns, block,
                                                                                  self._gzip_level)))
                    self._store_compressed(keep=_MAX_PENDING)
                else:
                    fil[self._aligned:self._aligned + cr] = self._buf
                self._aligned += cr

    def _store_compressed(self, keep: int = 0) -> None:
        """Store the oldest compressed chunks until ``keep`` are pending.
        A count, not "whichever are done", so the file layout does not depend on timing.
        A chunk the low-priority threads have not started, or not finished within
        :data:`_RUNNING_WAIT_S`, is deflated here instead (same bytes): on a busy machine a
        nice-19 thread gets only a small share of a core (a 2-thread run with writing at load
        4-5 spent ~4 s of its 6.7 s waiting, 2.8 s on CPU: such waits, without a limit)."""
        fil = self._ds["filaments"]
        while len(self._pending) > keep:
            row, block, future = self._pending.popleft()
            chunks = None
            if not future.cancel():  # started: give it about one chunk's deflate time
                try:
                    chunks = future.result(timeout=_RUNNING_WAIT_S)
                except FutureTimeout:
                    pass
            if chunks is None:  # not started, or starved: deflate it here at normal priority
                chunks = _deflate_columns(block, self._gzip_level)
            for col, data in enumerate(chunks):
                fil.id.write_direct_chunk((row, col), data, filter_mask=0)

    def _write_small(self) -> None:
        """Write the buffered per-snapshot rows (time, offsets, released, removed)."""
        if not self._small:
            return
        snaps = self._ds
        k = len(self._small)
        first = self.n_snapshots - k
        times = np.array([r[0] for r in self._small], dtype=np.float64)
        offs = np.array([r[1] for r in self._small], dtype=np.int64)
        snaps["time"].resize((first + k,))
        snaps["time"][first:] = times
        snaps["offsets"].resize((first + k + 1,))
        snaps["offsets"][first + 1:] = offs
        for j, name in ((2, "released"), (3, "removed")):
            snaps[name].resize((first + k, self.n_sources))
            values = np.array([r[j] for r in self._small], dtype=np.float64)
            snaps[name][first:] = values.reshape(k, self.n_sources)
        self._small = []

    def flush(self) -> None:
        """Write the buffered rows and push everything to disk (before each checkpoint)."""
        self._store_compressed()
        self._write_small()
        fil = self._ds["filaments"]
        tail = self.n_rows - self._aligned
        fil.resize((self.n_rows, fil.shape[1]))
        if tail:
            fil[self._aligned:self.n_rows] = self._buf[:tail]
        self.fh.flush()

    def append(self, time: float, filaments: np.ndarray, released: np.ndarray | None = None,
               removed: np.ndarray | None = None, concentration: np.ndarray | None = None) -> None:
        """Append one snapshot: ``filaments`` (m, 5) float32 = x, y, z, sigma, source;
        ``concentration`` (n_gas, nx, ny[, nz]) [ppm] when the file has ``/concentration``."""
        fil = np.ascontiguousarray(filaments, dtype=np.float32).reshape(-1, len(FILAMENT_COLUMNS))
        n = self.n_snapshots
        conc = None
        if self._conc is not None:
            if concentration is None:
                raise ValueError("this plume file has /concentration: pass concentration= to append")
            conc = np.ascontiguousarray(concentration, dtype=np.float32).reshape(self._conc.shape[1:])
        rel, rem = (np.zeros(self.n_sources) if v is None else
                    np.asarray(v, dtype=np.float64).reshape(self.n_sources) for v in (released, removed))
        self._write_rows(fil)
        row = (np.float64(time), np.int64(self.n_rows), rel, rem)
        self._small.append(row)
        digests = self._digests
        digests["snapshots/filaments"].update(fil)
        for j, name in enumerate(("snapshots/time", "snapshots/offsets", "snapshots/released",
                                  "snapshots/removed")):
            digests[name].update(np.asarray(row[j]).reshape(-1))
        if conc is not None:
            ds = self._conc
            ds.resize((n + 1,) + ds.shape[1:])
            ds[n] = conc
            digests["concentration"].update(conc)
        self.n_snapshots += 1
        if len(self._small) >= _SMALL_ROWS:
            self._write_small()

    def finish(self, extra_attrs: dict[str, Any] | None = None) -> None:
        """Write the buffered rows, mark the file complete and close it."""
        self.flush()
        for key, value in (extra_attrs or {}).items():
            self.fh.attrs[key] = json.dumps(value) if isinstance(value, dict) else value
        self.fh.attrs["complete"] = 1
        # Content checksum (verified by `plumebench validate`), stamped last; the snapshot
        # datasets' digests were kept while appending, the rest is small and read back.
        from .checksum import stamp_checksum
        stamp_checksum(self.fh, {name: d.digest() for name, d in self._digests.items()})
        self._close(flush=False)

    def close(self) -> None:
        """Close without marking complete (buffered rows are written first when possible).
        When writing fails (disk full) the file is abandoned instead (see
        :func:`plumebench.write_errors.abandon_h5`) and the error propagates."""
        self._close(flush=self.fh.id.valid)

    def _close(self, flush: bool) -> None:
        """Flush (when asked) and close the file if it is open, abandoning it when that
        fails; the compression pool is shut down in every case."""
        try:
            if self.fh.id.valid:
                try:
                    if flush:
                        self.flush()
                    self.fh.close()
                except BaseException:
                    abandon_h5(self.fh)
                    raise
        finally:
            self._shutdown()

    def _shutdown(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _lower_thread_priority() -> None:
    """Run this compression thread at the lowest priority (Linux: per-thread nice 19).

    The filament update's OpenMP threads then keep both cores and the deflating fills the
    gaps between steps (measured on the 1000/s benchmark: 2.3-2.9 s -> 1.7-1.8 s with
    writing); a chunk the main thread needs is deflated by the main thread itself
    (:meth:`PlumeWriter._store_compressed`), so a busy machine cannot starve the run."""
    if not sys.platform.startswith("linux"):  # elsewhere a thread id is no PRIO_PROCESS target
        return
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), _COMPRESS_NICE)
    except OSError:  # not permitted (some sandboxes): keep the default priority
        pass


#: zlib strategy of the filament chunks deflated here.  Run-length matching only: after the
#: byte shuffle a column's high bytes come in long runs and its low bytes are noise, which
#: no match search compresses; on the reference case's filament columns it deflated 1.4-2.2x
#: faster than the default strategy at the same level, into 0.6-12 % smaller chunks (the x
#: column 5 % larger).  Any deflate stream is valid for HDF5's gzip filter, so readers see
#: no difference; the data (and the content checksum) are the same either way.
DEFLATE_STRATEGY = zlib.Z_RLE


def _deflate_columns(block: np.ndarray, level: int) -> list[bytes]:
    """The stored bytes of one row block's column chunks: HDF5's byte shuffle (all first
    bytes of the 4-byte values, then all second bytes, ...) followed by zlib deflate
    (:data:`DEFLATE_STRATEGY`), which the dataset's gzip filter reads back.  Runs in a
    worker thread."""
    out = []
    for col in range(block.shape[1]):
        values = np.ascontiguousarray(block[:, col])
        shuffled = np.ascontiguousarray(values.view(np.uint8).reshape(-1, values.itemsize).T)
        packer = zlib.compressobj(level, zlib.DEFLATED, zlib.MAX_WBITS, 8, DEFLATE_STRATEGY)
        out.append(packer.compress(shuffled) + packer.flush())
    return out


def _compression_kwargs(compression: str) -> dict[str, Any]:
    if compression == "gzip":
        return {"compression": "gzip", "compression_opts": GZIP_LEVEL}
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
