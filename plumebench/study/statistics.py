"""Summary statistics of trial rows: success rates, times, distances, intervals.

Conventions (the thesis' tables, chapter 5): time and distance are summarised over the
*successful* trials only; the success rate is over the trials that ran to an outcome.
Trials whose code raised (``error`` non-empty) are counted apart (``n_errors``) and left
out of every rate and mean, because they measure a software fault, not the algorithm.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Iterable, Sequence

import numpy as np

Z95 = 1.959963984540054  # two-sided 95 % quantile of the standard normal


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion.

    Parameters
    ----------
    successes : int
        Number of successes k (0 <= k <= n).
    n : int
        Number of trials; ``n == 0`` gives ``(nan, nan)``.
    z : float
        Normal quantile (1.96 for 95 %).

    Returns
    -------
    (low, high) : tuple of float
        Bounds in [0, 1].
    """
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, {n}], got {successes}")
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = (z / denom) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def bootstrap_mean_interval(values: Sequence[float], seed: int = 0, n_resamples: int = 2000,
                            level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean, deterministic for ``seed``.

    Parameters
    ----------
    values : sequence of float
        Samples (e.g. times [s] of the successful trials).
    seed : int
        Seed of the resampling generator.
    n_resamples : int
        Bootstrap resamples.
    level : float
        Coverage (0.95 = 95 %).

    Returns
    -------
    (low, high) : tuple of float
        In the unit of ``values``; ``(nan, nan)`` for no values, ``(v, v)`` for one.
    """
    x = np.asarray(list(values), dtype=float)
    if x.size == 0:
        return (math.nan, math.nan)
    if x.size == 1:
        return (float(x[0]), float(x[0]))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_resamples, x.size))
    means = x[idx].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return (float(low), float(high))


def _mean_sd_median(values: Sequence[float]) -> tuple[float, float, float]:
    x = np.asarray(list(values), dtype=float)
    if x.size == 0:
        return (math.nan, math.nan, math.nan)
    sd = float(x.std(ddof=1)) if x.size > 1 else 0.0
    return (float(x.mean()), sd, float(np.median(x)))


@dataclass(frozen=True)
class AlgorithmSummary:
    """Summary of one algorithm's trials in one experiment.

    Times in s, distances in m, rates and efficiencies as fractions.  ``*_mean``/``_sd``
    (sample std, ddof=1)/``_median`` of time, distance and efficiency are over successes;
    the declaration error is over trials that declared an estimate.
    """

    algorithm: str
    n_trials: int              # trials with an outcome (errors excluded)
    n_errors: int              # trials whose code raised
    successes: int
    success_rate: float
    success_ci_low: float
    success_ci_high: float
    time_mean: float
    time_sd: float
    time_median: float
    time_ci_low: float         # bootstrap interval of the mean time of successes
    time_ci_high: float
    distance_mean: float
    distance_sd: float
    distance_median: float
    efficiency_mean: float     # optimal path length / distance travelled
    efficiency_median: float
    n_declared: int
    declaration_error_mean: float
    declaration_error_sd: float
    declaration_error_median: float
    declared_within_radius: int
    gas_at_start_rate: float

    def as_dict(self) -> dict:
        return asdict(self)


def _float(row: dict, key: str) -> float | None:
    value = row.get(key)
    if value is None or value == "":
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(out) else out


def _truthy(value) -> bool:
    if isinstance(value, str):
        return value.strip().lower() in ("1", "true", "yes")
    return bool(value)


def is_error_row(row: dict) -> bool:
    """True when the trial's code raised (row ``error`` is a non-empty cause)."""
    return bool(row.get("error"))


def summarize_algorithm(rows: Iterable[dict], algorithm: str, success_radius: float = 0.5,
                        bootstrap_seed: int = 0, n_resamples: int = 2000) -> AlgorithmSummary:
    """Summarise the rows of one algorithm (rows of other algorithms are ignored).

    Parameters
    ----------
    rows : iterable of dict
        Trial rows (fields of ``TrialResult.to_row``).
    algorithm : str
        Which algorithm.
    success_radius : float
        Radius [m] for "declared within radius" of the particle filter's estimate.
    bootstrap_seed, n_resamples
        Seed and size of the bootstrap of the mean time.
    """
    mine = [r for r in rows if r.get("algorithm") == algorithm]
    errors = [r for r in mine if is_error_row(r)]
    done = [r for r in mine if not is_error_row(r)]
    wins = [r for r in done if _truthy(r.get("success"))]
    n, k = len(done), len(wins)
    times = [t for t in (_float(r, "time") for r in wins) if t is not None]
    dists = [d for d in (_float(r, "distance") for r in wins) if d is not None]
    effs = []
    for r in wins:
        opt, dist = _float(r, "optimal_path_length"), _float(r, "distance")
        if opt is not None and dist is not None and dist > 0:
            # Not clipped: a success ends within the success radius of the source, so a
            # direct run can travel slightly less than the path to the source itself.
            effs.append(opt / dist)
    decl = [e for e in (_float(r, "estimate_error") for r in done
                        if _truthy(r.get("declared"))) if e is not None]
    t_mean, t_sd, t_med = _mean_sd_median(times)
    d_mean, d_sd, d_med = _mean_sd_median(dists)
    e_mean, _, e_med = _mean_sd_median(effs)
    x_mean, x_sd, x_med = _mean_sd_median(decl)
    lo, hi = wilson_interval(k, n)
    t_lo, t_hi = bootstrap_mean_interval(times, seed=bootstrap_seed, n_resamples=n_resamples)
    gas = [r for r in done if r.get("gas_at_start") not in (None, "")]
    return AlgorithmSummary(
        algorithm=algorithm, n_trials=n, n_errors=len(errors), successes=k,
        success_rate=(k / n) if n else math.nan, success_ci_low=lo, success_ci_high=hi,
        time_mean=t_mean, time_sd=t_sd, time_median=t_med, time_ci_low=t_lo, time_ci_high=t_hi,
        distance_mean=d_mean, distance_sd=d_sd, distance_median=d_med,
        efficiency_mean=e_mean, efficiency_median=e_med,
        n_declared=len(decl), declaration_error_mean=x_mean, declaration_error_sd=x_sd,
        declaration_error_median=x_med,
        declared_within_radius=sum(1 for e in decl if e <= success_radius),
        gas_at_start_rate=(sum(_truthy(r["gas_at_start"]) for r in gas) / len(gas)) if gas else math.nan,
    )


def summarize(rows: Sequence[dict], algorithms: Sequence[str] | None = None,
              success_radius: float = 0.5, bootstrap_seed: int = 0) -> list[AlgorithmSummary]:
    """One :class:`AlgorithmSummary` per algorithm, in the given (or first-seen) order."""
    if algorithms is None:
        algorithms = list(dict.fromkeys(r.get("algorithm") for r in rows))
    return [summarize_algorithm(rows, a, success_radius, bootstrap_seed) for a in algorithms]
