"""Run a dispersion to a ``plume.h5``: streaming write, atomic rename, checkpoints, resume.

Files next to the output ``plume.h5`` while a run is in progress:

- ``plume.h5.partial``: the output being written (a valid HDF5 file with ``complete = 0``);
- ``plume.h5.checkpoint``: the simulation state at the last checkpointed snapshot (live
  filaments, RNG state, release accumulators, counters, number of snapshots written, and a
  fingerprint of the inputs).

On success the partial file is renamed to ``plume.h5`` and the checkpoint deleted.  On
Ctrl-C (also during the warm-up) the run stops after the current step, checkpoints it and
keeps both files (the previous ``plume.h5``, if any, is untouched); ``--resume`` continues
from the checkpoint, giving the same bytes of data as an uninterrupted run.  A checkpoint
is never deleted silently: a rerun without ``--resume`` refuses to start until it is given
``--resume`` or ``--restart`` (discard it).  On any other failure (bad input, a failing
write: disk full is one line) both are deleted.  While it runs the process holds the lock of
``plume.h5`` (:mod:`plumebench.locking`), so a second run on the same output stops at once
with "another plumebench process is writing ..." (the partial name can then stay fixed,
which ``--resume`` needs).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
from pathlib import Path

import h5py
import numpy as np

from plumebench.errors import FileFormatError, PlumebenchError
from plumebench.fileio import check_writable_output, sha256_file
from plumebench.interrupts import DeferredInterrupt
from plumebench.locking import target_lock
from plumebench.progress import Progress
from plumebench.seeds import check_seed, seed_attr
from plumebench.write_errors import abandon_open_h5, h5_output, reraise_write_error
from plumebench.formats.windfile import read_wind_file
from .config import Stage2Config
from plumebench.formats.plumefile import PlumeWriter, sources_array
from .simulation import Simulation

CHECKPOINT_FORMAT = "plumebench.plume-checkpoint"
_STATE_ARRAYS = ("pos", "birth_step", "src", "uid", "accumulator", "released_count", "removed_count")


def partial_path(out: Path) -> Path:
    """The in-progress output next to ``out``."""
    return out.with_name(out.name + ".partial")


def checkpoint_path(out: Path) -> Path:
    """The resume checkpoint next to ``out``."""
    return out.with_name(out.name + ".checkpoint")


def _fingerprint(parameters: dict, wind_sha: str, scenario_text: str, compression: str) -> str:
    blob = json.dumps({"p": parameters, "w": wind_sha, "s": scenario_text, "c": compression},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def save_checkpoint(path: Path, state: dict, n_snapshots: int, fingerprint: str) -> None:
    """Write a checkpoint atomically (temp file + rename)."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with h5_output(tmp) as fh:  # a failed write must not crash HDF5 at exit
            fh.attrs["format"] = CHECKPOINT_FORMAT
            fh.attrs["fingerprint"] = fingerprint
            fh.attrs["n_snapshots"] = int(n_snapshots)
            fh.attrs["step_index"] = int(state["step_index"])
            fh.attrs["rng_state"] = state["rng_state"]
            for key in _STATE_ARRAYS:
                fh.create_dataset(key, data=state[key])
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()  # the previous checkpoint, if any, stays
        raise


def load_checkpoint(path: Path) -> tuple[dict, int, str]:
    """Read a checkpoint: (state, n_snapshots, fingerprint)."""
    try:
        with h5py.File(path, "r") as fh:
            if fh.attrs.get("format") != CHECKPOINT_FORMAT:
                raise FileFormatError(f"{path}: not a plumebench checkpoint")
            state = {key: fh[key][...] for key in _STATE_ARRAYS}
            state["step_index"] = int(fh.attrs["step_index"])
            rng = fh.attrs["rng_state"]
            state["rng_state"] = rng.decode() if isinstance(rng, bytes) else str(rng)
            fp = fh.attrs["fingerprint"]
            return state, int(fh.attrs["n_snapshots"]), fp.decode() if isinstance(fp, bytes) else str(fp)
    except (OSError, KeyError) as exc:
        raise FileFormatError(f"{path}: unreadable checkpoint ({exc.__class__.__name__}); "
                              f"rerun with --restart to discard it") from None


def _sources_table(sim: Simulation) -> np.ndarray:
    rows = []
    for s, src in enumerate(sim.sources):
        c = src.config
        rows.append(dict(name=c.name or f"source{s}", gas=src.gas, gas_index=int(sim.source_gas[s]),
                         shape=c.shape, position=c.position, radius=c.radius, size=c.size, rate=c.rate,
                         c0_ppm=c.c0_ppm, sigma0=c.sigma0, start=c.start, stop=c.stop,
                         moles_per_filament=float(sim.moles_per_filament[s])))
    return sources_array(rows)


def _concentration(sim: Simulation, filaments: np.ndarray) -> np.ndarray | None:
    kind = sim.config.concentration_grid
    if kind == "none":
        return None
    from .concentration import concentration_on_grid, concentration_on_slice  # numba: only when asked for

    args = (filaments, sim.c0, sim.sigma0, sim.grid)
    if kind == "volume":
        return concentration_on_grid(*args, cutoff_sigmas=sim.config.cutoff_sigmas,
                                     source_gas=sim.source_gas, occupancy=sim.occupancy)
    return concentration_on_slice(*args, height=sim.config.slice_height, cutoff_sigmas=sim.config.cutoff_sigmas,
                                  source_gas=sim.source_gas, occupancy=sim.occupancy)


# Not an API: the tests' ``stop_after_snapshots`` fixture (tests/conftest.py) sets it to
# stop a run after that many snapshots with a checkpoint and KeyboardInterrupt, as a Ctrl-C
# at a snapshot boundary would, so resume can be tested at exact snapshot counts.
_STOP_AFTER_SNAPSHOTS: int | None = None


def run_dispersion(wind_path: str | os.PathLike, scenario: Stage2Config,
                   out_path: str | os.PathLike, seed: int | None = None, duration: float | None = None,
                   resume: bool = False, force: bool = False, progress: bool = True,
                   compression: str = "gzip", checkpoint_every: float = 20.0, write: bool = True,
                   stats: dict | None = None, threads: int | None = None,
                   restart: bool = False) -> Path:
    """Simulate the scenario's sources in the wind file's flow and write ``out_path``.

    Parameters
    ----------
    wind_path : path
        A ``wind.h5`` (stage 1).
    scenario : Stage2Config
        The scenario's ``[[sources]]`` and ``[dispersion]`` tables with its name, path and
        text (``Scenario.stage2``; any object with these attributes works, e.g. a Scenario).
    out_path : path
        The ``plume.h5`` to create (not overwritten unless ``force``).
    seed : int or None
        Overrides ``[dispersion].seed`` (0 .. 2**64 - 1).
    duration : float or None
        Overrides ``[dispersion].duration`` [s].
    resume : bool
        Continue an interrupted run from ``<out>.checkpoint`` (same inputs required).
    restart : bool
        Discard the checkpoint of an interrupted run and start again (without it, or
        ``resume``, an existing checkpoint is an error).
    force : bool
        Overwrite an existing output.
    progress : bool
        Show a progress bar on stderr.
    compression : {"gzip", "zstd", "none"}
        Filter of the filament and concentration datasets (zstd needs hdf5plugin).
    checkpoint_every : float
        Wall-clock seconds between checkpoints (0 = at every snapshot).
    write : bool
        False runs the simulation without any output (benchmarks); returns ``out_path``.
    stats : dict or None
        Filled with run figures: ``filament_steps``, ``n_snapshots``, ``max_live``.
    threads : int or None
        Threads of the filament update (default: :func:`plumebench.threads.default_threads`, one per CPU); the results do
        not depend on it.

    Returns
    -------
    Path
        The output file.

    Raises
    ------
    PlumebenchError
        Bad wind file, bad scenario values, unwritable output, a failed write.
    """
    out = Path(out_path)
    scen = scenario
    if compression not in ("gzip", "zstd", "none"):
        raise PlumebenchError(f"compression: unknown filter {compression!r} (gzip, zstd, none)")
    if seed is not None:
        seed = check_seed(seed, "--seed")
    if resume and restart:
        raise PlumebenchError("--resume and --restart exclude each other")
    if write:
        check_writable_output(out, force)
        with target_lock(out):
            return _run_to_file(wind_path, scen, out, seed, duration, resume, restart, progress,
                                compression, checkpoint_every, stats, threads)
    wind = read_wind_file(wind_path)
    sim = Simulation(wind, scen.sources, scen.dispersion, seed=seed, duration=duration, where=str(scen.path),
                     threads=threads)
    if stats is not None:
        stats["simulation"] = sim
    _simulate(sim, None, None, None, "", progress, checkpoint_every)
    return out


def _run_to_file(wind_path, scen, out: Path, seed, duration, resume: bool, restart: bool, progress: bool,
                 compression: str, checkpoint_every: float, stats, threads) -> Path:
    """:func:`run_dispersion` writing ``out``, with the output's lock held."""
    wind = read_wind_file(wind_path)
    sim = Simulation(wind, scen.sources, scen.dispersion, seed=seed, duration=duration, where=str(scen.path),
                     threads=threads)
    if stats is not None:
        stats["simulation"] = sim
    if compression == "zstd":
        from plumebench.formats.plumefile import _compression_kwargs
        _compression_kwargs("zstd")  # fail now, before any work, when hdf5plugin is missing
    wind_sha = sha256_file(wind_path)
    parameters = sim.parameters()
    parameters["compression"] = compression
    fingerprint = _fingerprint(parameters, wind_sha, scen.text, compression)
    part, ckpt = partial_path(out), checkpoint_path(out)
    start_snapshot = 0
    if resume:
        if not ckpt.exists() or not part.exists():
            raise PlumebenchError(f"{out}: nothing to resume (no {ckpt.name} and {part.name})")
        state, start_snapshot, fp = load_checkpoint(ckpt)
        if fp != fingerprint:
            raise PlumebenchError(f"{ckpt}: made with other inputs (wind, scenario, seed, duration or "
                                  f"compression differ); rerun with --restart to discard it")
        try:
            sim.set_state(state)
        except ValueError as exc:
            raise PlumebenchError(f"{ckpt}: {exc}; rerun with --restart to discard it") from None
    else:
        if ckpt.exists() and part.exists() and not restart:  # resumable: the user decides
            raise PlumebenchError(f"{ckpt}: an interrupted run of {out.name} can be continued; rerun with "
                                  f"--resume to continue it or --restart to discard it")
        for stale in (part, ckpt):
            with contextlib.suppress(FileNotFoundError):
                stale.unlink()
    writer = None
    boundary: dict = {}  # state at the last snapshot written, for a checkpoint on Ctrl-C
    try:
        if resume:
            writer = PlumeWriter.reopen(part, start_snapshot)
        else:
            conc = None
            if sim.config.concentration_grid != "none":
                conc = {"kind": sim.config.concentration_grid, "n_gas": len(sim.gases),
                        "height": sim.config.slice_height, "cutoff_sigmas": sim.config.cutoff_sigmas}
            attrs = {"seed": seed_attr(sim.seed), "wind_sha256": wind_sha, "wind_file": Path(wind_path).name,
                     "parameters": parameters, "scenario": scen.text, "scenario_name": scen.name,
                     "stationary_window": np.asarray(sim.stationary_window, dtype=np.float64)}
            writer = PlumeWriter(part, wind.grid, wind.occupancy, wind.velocity, wind.frame_interval,
                                 wind.loop, _sources_table(sim), sim.gases, attrs,
                                 wind_generator=str(wind.attrs.get("generator", "")),
                                 compression=compression, concentration=conc)
        with DeferredInterrupt() as stop:
            _simulate(sim, writer, ckpt, fingerprint, str(out), progress, checkpoint_every, boundary, stop)
        writer.finish({"released_moles": float(sim.released_moles().sum()),
                       "removed_moles": float(sim.removed_moles().sum())})
        os.replace(part, out)
        with contextlib.suppress(FileNotFoundError):
            ckpt.unlink()
        return out
    except KeyboardInterrupt:
        if writer is not None:
            writer.close()
        if boundary:  # the state is consistent between compiled calls and not past the next snapshot
            save_checkpoint(ckpt, sim.get_state(), boundary["n_snapshots"], fingerprint)
        if not ckpt.exists():  # nothing to resume from: leave nothing behind
            with contextlib.suppress(FileNotFoundError):
                part.unlink()
        raise
    except BaseException as exc:
        if writer is not None:
            with contextlib.suppress(Exception):
                writer.close()
        abandon_open_h5(part)  # e.g. PlumeWriter() failed half-way: no handle to close
        for leftover in (part, ckpt):
            with contextlib.suppress(FileNotFoundError):
                leftover.unlink()
        reraise_write_error(out, exc)
        if isinstance(exc, OSError):
            raise PlumebenchError(f"{out}: write failed ({exc.__class__.__name__}: {exc})") from None
        raise


def _simulate(sim: Simulation, writer: PlumeWriter | None, ckpt: Path | None, fingerprint: str | None,
              label: str, progress: bool, checkpoint_every: float,
              boundary: dict | None = None, stop: DeferredInterrupt | None = None) -> None:
    """Step through the remaining snapshots, appending each and checkpointing now and then.

    When ``stop.requested`` (Ctrl-C) the state after the current step goes into ``boundary``
    and KeyboardInterrupt is raised: the caller checkpoints it (warm-up included)."""
    t_end = sim.snapshot_time(sim.n_snapshots - 1)
    last_ckpt = time.monotonic()
    max_snapshots = _STOP_AFTER_SNAPSHOTS
    written = writer.n_snapshots if writer is not None else 0
    with Progress(f"dispersing {Path(label).name}".strip(), total=t_end, unit="s", enabled=progress) as bar:
        for index in range(written, sim.n_snapshots):
            target = sim.snapshot_step(index)
            while sim.step_index < target:
                sim.advance(target)  # one compiled call: up to one snapshot interval
                bar.update(sim.time, live=sim.n_live)
                if stop is not None and stop.requested and writer is not None:
                    boundary.update(n_snapshots=writer.n_snapshots)
                    raise KeyboardInterrupt("Ctrl-C: checkpointed after the current step")
            if writer is None:
                continue
            t_write = time.perf_counter()
            fil = sim.filaments()
            writer.append(sim.time, fil, sim.released_moles(), sim.removed_moles(), _concentration(sim, fil))
            sim.charge_to_last_call(time.perf_counter() - t_write)
            if boundary is not None:  # the state itself is copied only when a checkpoint is written
                boundary.update(n_snapshots=writer.n_snapshots)
            hook = max_snapshots is not None and writer.n_snapshots >= max_snapshots
            last = writer.n_snapshots == sim.n_snapshots
            if not last and (hook or time.monotonic() - last_ckpt >= checkpoint_every):
                writer.flush()
                save_checkpoint(ckpt, sim.get_state(), writer.n_snapshots, fingerprint)
                last_ckpt = time.monotonic()
            if hook and not last:
                raise KeyboardInterrupt(f"stopped after {max_snapshots} snapshots (tests' stop_after_snapshots)")
        bar.update(sim.time, live=sim.n_live)
