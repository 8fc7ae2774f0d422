"""Stage 2 benchmark on the reference case of issue 14 (run: python benchmarks/bench_dispersion.py).

Reference case: 10 x 6 x 2.5 m room at 0.1 m cells, all free, outlet layer at x >= 9.9 m,
other faces closed (``boundary = "wall"``), uniform wind 1 m/s along +x, point source
(2, 3, 0.5) m, C0 10 ppm, sigma0 0.10 m, gamma 1e-3 m^2/s, GADEN per-step noise 0.02 m at
dt 0.1 s converted to K, dt 0.1 s, 300 s, snapshots every 0.5 s.

Every measurement runs in a fresh process (``NUMBA_NUM_THREADS`` = the thread count) with a
warm kernel cache, times one whole :func:`run_dispersion` call (wind file read, set-up,
simulation, writing) and reports wall time, filament-steps, wall ns per filament-step and
the process's peak RSS (and its CPU time per filament-step, which a busy machine disturbs
less); the median of ``--repeat`` runs is printed.  "loaded" rows run with
one CPU-bound process per core started (and stopped) by the benchmark; each loaded run comes
right after an idle run of the same thread count, and the row prints the median of their
ratios (:func:`loaded_run`).  The cold row times the same 1000/s run in a process
whose kernel cache folder is empty (compilation included).  The control at the end runs two
1-thread processes side by side: how much slower each is than one alone bounds what 2
threads can gain on the machine (see :func:`side_by_side_slowdown`).

Targets (issue 14, quiet 2-core machine): 1000/s without writing <= 40 ns (1 thread),
<= 23 ns (2 threads); with writing (gzip) <= 2.1 s (1 thread), <= 1.7 s (2 threads);
100/s <= 35 ns (1 thread); loaded <= 2.5 x idle; peak RSS <= 120 MB (writing).

Options: ``--repeat N`` (3), ``--duration S`` (300), ``--compression gzip|zstd|none``,
``--no-load`` (skip the loaded rows), ``--no-cold``, ``--no-pair`` (skip the control).  The script only uses APIs that
older versions have too, so it can time another checkout (run it with that checkout's
python).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def reference_case(tmp: Path, rate: float, duration: float, size=(10.0, 6.0, 2.5), source=(2.0, 3.0, 0.5),
                   warmup: float = 0.0):
    """Write the case's wind file into ``tmp``; returns (wind path, scenario)."""
    import numpy as np

    from plumebench.scenario import parse_scenario_text
    from plumebench.stage2_dispersion.model import from_gaden
    try:
        from plumebench.formats.grid import OUTLET, Grid
        from plumebench.formats.windfile import WindData, write_wind_file
    except ImportError:  # before the formats package
        from plumebench.stage1_wind.grid import OUTLET, Grid
        from plumebench.stage1_wind.windfile import WindData, write_wind_file

    shape = tuple(int(round(s / 0.1)) for s in size)
    grid = Grid((0.0, 0.0, 0.0), 0.1, shape)
    occ = np.zeros(grid.shape, dtype=np.uint8)
    occ[-1:, :, :] = OUTLET  # the last cell layer along x
    vel = np.zeros((1,) + grid.shape + (3,), dtype=np.float32)
    vel[..., 0] = 1.0
    wind = tmp / "wind.h5"
    write_wind_file(wind, WindData(grid, occ, vel, attrs={"generator": "benchmark"}), force=True)
    g = from_gaden(filament_initial_std=10.0, filament_growth_gamma=10.0, filament_noise_std=0.02,
                   time_step=0.1, ppm_filament_center=10.0, num_filaments_sec=rate)
    text = f"""
[environment]
cell_size = 0.1
[environment.scene]
size = [{size[0]}, {size[1]}, {size[2]}]

[[sources]]
position = [{source[0]}, {source[1]}, {source[2]}]
rate = {g['rate']}
c0_ppm = {g['c0_ppm']}
sigma0 = {g['sigma0']}

[dispersion]
dt = {g['dt']}
snapshot_interval = 0.5
warmup = {warmup}
duration = {duration}
gamma = {g['gamma']}
eddy_diffusivity = {g['eddy_diffusivity']}
boundary = "wall"
"""
    return wind, parse_scenario_text(text, tmp / "bench.toml")


def run_case(rate: float, write: bool, compression: str, duration: float, warm_first: bool) -> dict:
    """One timed run in this (fresh) process; with ``warm_first``, a 1 s run loads the kernels first."""
    import resource

    from plumebench.stage2_dispersion.run import run_dispersion

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if warm_first:  # 20,000/s for 1 s: enough filaments for the parallel path too
            wind, scen = reference_case(tmp, 20000.0, 1.0)
            run_dispersion(wind, scen, tmp / "warm.h5", progress=False, force=True, compression=compression,
                           write=write)
        wind, scen = reference_case(tmp, rate, duration)
        stats: dict = {}
        plume = tmp / "plume.h5"
        t0, c0 = time.perf_counter(), time.process_time()
        run_dispersion(wind, scen, plume, progress=False, force=True, compression=compression, write=write,
                       stats=stats)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        return {"wall_s": wall, "cpu_s": cpu, "filament_steps": int(stats["simulation"].filament_steps),
                "file_mb": plume.stat().st_size / 1e6 if write else 0.0,
                "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def measure(rate, write, threads, args, cache_dir=None, warm_first=True) -> dict:
    """Run one case in a fresh process with ``threads`` numba threads."""
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    cmd = [sys.executable, __file__, "--case", str(rate), "1" if write else "0", "1" if warm_first else "0",
           "--compression", args.compression, "--duration", str(args.duration)]
    res = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


class CpuHogs:
    """One CPU-bound process per core while the ``with`` block runs."""

    def __enter__(self):
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count())]
        time.sleep(0.5)
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.kill()
        for p in self.procs:
            p.wait()


def side_by_side_slowdown(args) -> tuple[float, float]:
    """The machine's own ceiling for 2 threads: the wall time of a 1-thread run while a
    second, identical 1-thread run goes on beside it, over the time of one run alone (the
    median of ``--repeat`` pairs).  No threading is involved, so a ratio r > 1 is what the
    two cores lose by running this code together (shared execution units, caches, or the
    host's scheduling of the vCPUs): 2 threads can be at most 2 / r times faster than 1.
    Returns (median ratio, median time alone [s])."""
    from concurrent.futures import ThreadPoolExecutor

    ratios, alone = [], []
    for _ in range(args.repeat):
        one = measure(1000.0, False, 1, args)["wall_s"]
        with ThreadPoolExecutor(2) as pool:
            pair = [r["wall_s"] for r in pool.map(lambda _: measure(1000.0, False, 1, args), range(2))]
        ratios.append(sum(pair) / 2 / one)
        alone.append(one)
    return sorted(ratios)[len(ratios) // 2], sorted(alone)[len(alone) // 2]


def speed_probe() -> float:
    """Seconds of a fixed CPU-bound loop (best of 3): printed at the start and the end, it
    shows whether the machine's vCPUs changed speed during the benchmark (on this project's
    virtual machine they do, by up to 2x), which the load average does not show."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        sum(i * i for i in range(1_000_000))
        best = min(best, time.perf_counter() - t0)
    return best


def loaded_run(threads, args) -> tuple[dict, float, int]:
    """The 1000/s case beside one CPU hog per core, ``--repeat`` times, each run right after
    an idle run of the same thread count: the ratio to "its idle time" is then taken within
    seconds, under the same vCPU speed (which on this project's VM changes by up to 2x from
    one minute to the next).  Returns (median loaded run, median ratio, hogs)."""
    runs, ratios = [], []
    for _ in range(args.repeat):
        alone = measure(1000.0, False, threads, args)
        with CpuHogs() as hogs:
            loaded = measure(1000.0, False, threads, args)
        runs.append(loaded)
        ratios.append(loaded["wall_s"] / alone["wall_s"])
    best = sorted(runs, key=lambda r: r["wall_s"])[len(runs) // 2]
    return best, sorted(ratios)[len(ratios) // 2], len(hogs.procs)


def median_run(rate, write, threads, args) -> dict:
    runs = [measure(rate, write, threads, args) for _ in range(args.repeat)]
    best = sorted(runs, key=lambda r: r["wall_s"])[len(runs) // 2]
    best["peak_rss_mb"] = max(r["peak_rss_mb"] for r in runs)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--compression", default="gzip", choices=["gzip", "zstd", "none"])
    ap.add_argument("--no-load", action="store_true", help="skip the rows with CPU-bound processes beside")
    ap.add_argument("--no-cold", action="store_true", help="skip the empty-cache row")
    ap.add_argument("--no-pair", action="store_true", help="skip the control of two 1-thread runs side by side")
    ap.add_argument("--case", nargs=3, help=argparse.SUPPRESS)  # internal: RATE WRITE WARM in this process
    args = ap.parse_args()
    if args.case:
        print(json.dumps(run_case(float(args.case[0]), args.case[1] == "1", args.compression, args.duration,
                                  args.case[2] == "1")))
        return
    import plumebench

    print(f"plumebench {plumebench.__version__} from {Path(plumebench.__file__).parent.parent}")
    print(f"reference case: {args.duration:g} s at dt 0.1 s, snapshots every 0.5 s, compression "
          f"{args.compression}; {os.cpu_count()} CPUs; median of {args.repeat} fresh processes per row; "
          f"load average at start {os.getloadavg()[0]:.2f}")
    try:  # the core's vector path (absent from older checkouts)
        from plumebench.stage2_dispersion.advance import vector_level
        print(f"stage 2 core: {vector_level()} path (PLUMEBENCH_SIMD={os.environ.get('PLUMEBENCH_SIMD', 'unset')})")
    except ImportError:
        pass
    probe_start = speed_probe()
    print(f"speed probe (fixed Python loop, best of 3): {probe_start * 1e3:.1f} ms")
    measure(1000.0, True, 1, argparse.Namespace(compression=args.compression, duration=1.0))  # fill the cache
    rows = []  # (label, result, target text, passed)

    def row(label, r, target=None, ok=None):
        rows.append((label, r, target, ok))
        fs = r["filament_steps"]
        ns = r["wall_s"] / max(fs, 1) * 1e9
        verdict = "" if ok is None else ("ok" if ok else "MISSED")
        cpu = r["cpu_s"] / max(fs, 1) * 1e9
        print(f"{label:<34} {r['wall_s']:8.2f} {fs:12d} {ns:8.1f} {cpu:8.1f} {r['peak_rss_mb']:8.0f} {r['file_mb']:8.1f} "
              f"{os.getloadavg()[0]:6.2f}  {target or '':<18} {verdict}", flush=True)

    print(f"{'case':<34} {'wall s':>8} {'fil-steps':>12} {'ns/fs':>8} {'cpu ns':>8} {'RSS MB':>8} {'file MB':>8} "
          f"{'load':>6}  {'target':<18}")
    idle = {}
    for threads, target in ((1, 40.0), (2, 23.0)):
        r = idle[threads] = median_run(1000.0, False, threads, args)
        row(f"1000/s, {threads} thread{'s' if threads > 1 else ''}, no writing", r, f"<= {target:g} ns/fs",
            r["wall_s"] / r["filament_steps"] * 1e9 <= target)
    rss = 0.0
    for threads, target in ((1, 2.1), (2, 1.7)):
        target *= args.duration / 300.0  # the figures are for 300 s
        r = median_run(1000.0, True, threads, args)
        rss = max(rss, r["peak_rss_mb"])
        row(f"1000/s, {threads} thread{'s' if threads > 1 else ''}, writing", r, f"<= {target:.2f} s",
            r["wall_s"] <= target)
    r = median_run(100.0, False, 1, args)
    row("100/s, 1 thread, no writing", r, "<= 35 ns/fs", r["wall_s"] / r["filament_steps"] * 1e9 <= 35.0)
    if not args.no_load:
        for threads in (1, 2):
            r, ratio, hogs = loaded_run(threads, args)
            row(f"1000/s, {threads} thread{'s' if threads > 1 else ''}, {hogs} CPU hogs", r,
                f"{ratio:.2f} x idle <= 2.5", ratio <= 2.5)
    if not args.no_cold:
        with tempfile.TemporaryDirectory() as cache:
            r = measure(1000.0, False, 2, args, cache_dir=cache, warm_first=False)
        row("1000/s, 2 threads, empty cache", r, "(compiles)")
    print(f"peak RSS with writing: {rss:.0f} MB [target <= 120 MB] {'ok' if rss <= 120 else 'MISSED'}")
    one, two = idle[1]["wall_s"], idle[2]["wall_s"]
    print(f"2 threads vs 1 (idle): {one / two:.2f} x faster")
    if not args.no_pair:
        ratio, alone = side_by_side_slowdown(args)
        print(f"control: two 1-thread runs side by side each take {ratio:.2f} x the time of one alone "
              f"({alone:.2f} s): on this machine 2 threads can be at most {2 / ratio:.2f} x faster than 1")
    print("ns/fs = wall time of the whole run / filament-steps (release, update, output, writing); cpu ns = the\n"
          "process's CPU time (all its threads) / filament-steps: on a busy machine the steadier figure;\n"
          "load = the 1-minute load average when the row finished (other processes, CPU hogs included)")
    probe_end = speed_probe()
    print(f"load average at the end: {os.getloadavg()[0]:.2f}; speed probe {probe_end * 1e3:.1f} ms "
          f"({probe_end / probe_start:.2f} x the start's: other than ~1 means the vCPUs changed speed)")


if __name__ == "__main__":
    main()
