"""The whole study (the thesis' four experiments) and the demo.

``run_study`` runs every experiment into ``DIR/<experiment>/`` and writes ``DIR/report.md``
and ``DIR/timing.json``.  ``run_demo`` is the README's main-job command: experiment 3 with a
few trials per algorithm, sized to finish within 3 minutes on 2 cores.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable, Sequence

from plumebench.study import records
from plumebench.study.experiment import ExperimentResult, run_experiment
from plumebench.study.report import carry_discussion, study_report
from plumebench.study.thesis import EXPERIMENTS

#: Demo settings: trials per algorithm (the thesis' 5 runs per cell) and the dispersion
#: duration override [s] (None: the scenario's, so the demo and ``experiment`` share the
#: cached plume; a shorter plume would only repeat sooner, since trials loop its window).
DEMO_EXPERIMENT = "exp3_central_obstacle"
DEMO_TRIALS = 5
DEMO_DURATION: float | None = None


def _read_json(path: Path) -> dict:
    import json

    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}


def _relative(path: Path, base: Path) -> str:
    try:
        return Path(os.path.relpath(path, base)).as_posix()
    except ValueError:
        return Path(path).as_posix()


def run_study(out_dir: str | os.PathLike, trials: int | None = None, workers: int = 1,
              experiments: Sequence[str] = EXPERIMENTS, log: Callable[[str], None] | None = None,
              **experiment_kwargs) -> tuple[list[ExperimentResult], dict]:
    """Run every experiment, then ``report.md`` and ``timing.json`` in ``out_dir``.

    Parameters
    ----------
    out_dir : path
    trials : int or None
        Trials per algorithm and experiment (default each scenario's ``[trial].trials``).
    workers : int
    experiments : sequence of str
        Scenario names (default the four study experiments).
    experiment_kwargs
        Passed on to :func:`plumebench.study.experiment.run_experiment` (backend, cache,
        injected stages, ...).

    Returns
    -------
    (results, timing)
    """
    say = log or (lambda _m: None)
    out = records.check_output_dir(Path(out_dir))
    if trials is not None and int(trials) <= 0:
        from plumebench.errors import ConfigError

        raise ConfigError(f"--trials {trials}: must be > 0")
    t0 = time.perf_counter()
    results = []
    for name in experiments:
        results.append(run_experiment(name, out / name, trials=trials, workers=workers, log=say,
                                      **experiment_kwargs))
    total = time.perf_counter() - t0
    timing = {
        "total_wall_seconds": total, "workers": int(workers),
        "backend": experiment_kwargs.get("backend", "process"), "cpu_count": os.cpu_count(),
        "experiments": {r.name: r.timing for r in results},
        "precompute_seconds": sum(r.timing["precompute_seconds"] for r in results),
        "trials_seconds": sum(r.timing["trials_seconds"] for r in results),
        "trials_run_now": sum(r.ran_now for r in results),
        "note": "wall time of this invocation; cached stages and resumed trials are not re-timed",
    }
    previous = _read_json(out / "timing.json")
    did_nothing = timing["trials_run_now"] == 0 and not any(
        r.prepared.built_wind or r.prepared.built_plume for r in results)
    if did_nothing and previous.get("trials_run_now", 0) > 0:
        # Only the outputs were rewritten: keep the timing of the run that made the results.
        say(f"no trial or stage ran; {out / 'timing.json'} keeps the timing of the run that produced the trials")
        timing = previous
    entries = [{"name": r.name, "summaries": r.summaries, "notes": r.notes, "trials": r.trials,
                "figures": [_relative(p, out) for p in r.figures]} for r in results]
    report_path = out / "report.md"
    previous = report_path.read_text(encoding="utf-8") if report_path.is_file() else None
    records.write_text(report_path, carry_discussion(study_report(entries, timing), previous))
    records.write_json(out / "timing.json", timing)
    return results, timing


def run_demo(out_dir: str | os.PathLike = "plumebench-demo", trials: int = DEMO_TRIALS,
             workers: int | None = None, duration: float | None = DEMO_DURATION,
             log: Callable[[str], None] | None = None, **experiment_kwargs) -> ExperimentResult:
    """Experiment 3 with ``trials`` trials per algorithm on a ``duration`` s plume.

    Refuses nothing: finished trials in ``out_dir`` are reused, or discarded when they
    belong to other inputs (e.g. an edited scenario)."""
    workers = workers or min(2, os.cpu_count() or 1)
    experiment_kwargs.setdefault("restart_stale", True)
    return run_experiment(DEMO_EXPERIMENT, out_dir, trials=trials, workers=workers, duration=duration,
                          log=log, **experiment_kwargs)
