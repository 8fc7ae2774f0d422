"""Wall time of the whole study (precompute included); target <= 10 minutes on 2 cores.

Usage::

    python benchmarks/bench_study.py                 # run `plumebench study` into a fresh folder
    python benchmarks/bench_study.py --read DIR      # only read DIR/timing.json of a finished run
    python benchmarks/bench_study.py --trials 5      # a smaller study (the figure is then not the target's)
    python benchmarks/bench_study.py --demo          # `plumebench demo` from an empty cache (target <= 3 min)

A fresh run uses an empty cache folder (so stages 1 and 2 are timed too) unless ``--cache``
names one.  Prints the total wall time, the precompute and trial parts per experiment, the
worker count, and whether the target holds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

TARGET_SECONDS = 600.0
DEMO_TARGET_SECONDS = 180.0
FULL_TRIALS = 50


def print_timing(timing: dict, source: str) -> None:
    print(f"study timing ({source})")
    print(f"  workers {timing['workers']} ({timing.get('backend')}), cpus {timing.get('cpu_count')}")
    for name, t in timing.get("experiments", {}).items():
        print(f"  {name:26s} precompute {t['precompute_seconds']:7.1f} s  trials {t['trials_seconds']:7.1f} s "
              f"({t['trials_run_now']} run now, {t['trials_per_algorithm']} per algorithm)  "
              f"wall {t['wall_seconds']:7.1f} s")
    total = timing["total_wall_seconds"]
    experiments = timing.get("experiments", {}).values()
    per_algo = sorted({t["trials_per_algorithm"] for t in experiments})
    ran = timing.get("trials_run_now", 1) > 0
    full = bool(per_algo) and min(per_algo) >= FULL_TRIALS and ran
    if full:
        verdict = "met" if total <= TARGET_SECONDS else "NOT met"
    elif not ran:
        verdict = "not applicable: no trial ran in this invocation"
    else:
        verdict = f"not applicable: {per_algo} trials per algorithm, the target is for {FULL_TRIALS}"
    print(f"  total wall time {total:.1f} s = {total / 60:.2f} min (target <= {TARGET_SECONDS / 60:.0f} min: {verdict})")
    if ran and not full and experiments:
        # Rough: precompute and outputs as measured, trials scaled linearly to 50 per algorithm.
        est = sum(t["precompute_seconds"] + t["outputs_seconds"]
                  + t["trials_seconds"] * FULL_TRIALS / max(t["trials_per_algorithm"], 1) for t in experiments)
        print(f"  extrapolated to {FULL_TRIALS} trials per algorithm: about {est / 60:.1f} min (linear estimate)")
    if timing.get("trials_run_now", 1) == 0:
        print("  note: every trial was already done (resumed run); this is not a full study time")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--read", type=Path, help="read DIR/timing.json instead of running")
    ap.add_argument("--out", type=Path, help="study folder (default: a temporary folder)")
    ap.add_argument("--cache", type=Path, help="cache folder (default: empty, inside the study folder)")
    ap.add_argument("--trials", type=int, default=None, help="trials per algorithm (default 50)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--demo", action="store_true", help="time the demo instead of the study")
    args = ap.parse_args(argv)
    if args.demo:
        from plumebench.study.study import run_demo

        out = args.out or Path(tempfile.mkdtemp(prefix="bench-demo-"))
        t0 = time.perf_counter()
        res = run_demo(out, workers=min(args.workers, 2), cache_root=args.cache or out / "cache", progress=False)
        total = time.perf_counter() - t0
        print(f"demo: {res.trials} trials x {len(res.algorithms)} algorithms, {res.timing['workers']} workers, "
              f"precompute {res.timing['precompute_seconds']:.1f} s, trials {res.timing['trials_seconds']:.1f} s, "
              f"total {total:.1f} s (target <= {DEMO_TARGET_SECONDS:.0f} s: "
              f"{'met' if total <= DEMO_TARGET_SECONDS else 'NOT met'})")
        return 0
    if args.read:
        timing = json.loads((args.read / "timing.json").read_text())
        print_timing(timing, str(args.read / "timing.json"))
        return 0
    from plumebench.study.study import run_study

    out = args.out or Path(tempfile.mkdtemp(prefix="bench-study-"))
    cache = args.cache or (out / "cache")
    t0 = time.perf_counter()
    _, timing = run_study(out, trials=args.trials, workers=args.workers, cache_root=cache, progress=sys.stderr.isatty(),
                          log=lambda m: print(m, file=sys.stderr))
    print_timing(timing, f"fresh run in {out}, cache {cache}")
    print(f"  (measured around run_study: {time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
