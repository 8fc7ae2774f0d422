"""The particle filter of Li, Meng, Wang & Zeng (2011) as used by the thesis (4.1.4; notes 1d).

The wind is assumed homogeneous but time-varying.  A *wind history* of ``M`` mean air
velocities ``v_0 .. v_{M-1}`` [m/s] (oldest first), one per interval ``dt`` [s], tells where
a puff released ``k`` intervals ago has drifted: ``d_k = dt * sum_{j>=k} v_j`` [m].  A
source at ``s`` explains a detection at the robot ``r`` when ``r - s`` is close to some
``d_k``:

    f_k = exp(-dx_k^2 / (2 sx^2 tau_k)) exp(-dy_k^2 / (2 sy^2 tau_k)) / (2 pi sx sy tau_k)
    P(miss | s) = prod_k (1 - min(mu Sp f_k, 1)),    P(hit | s) = 1 - P(miss | s)

with ``(dx_k, dy_k) = r - s - d_k``, ``tau_k = (M - k) dt`` and ``(sx, sy)`` the per-axis
population standard deviation of the history [m/s], floored at ``sigma_floor`` (a steady
wind would give 0 and a division by zero).  ``sx^2 tau`` is the code's heuristic puff
spread (m^2/s * s); we keep it.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Callable

import numpy as np

Point = tuple[float, float]

# Smallest likelihood a particle can get, so that an update never zeroes every weight.
LIKELIHOOD_FLOOR = 1e-12
# A hit whose probability under the whole particle set (sum of w * P(hit | s)) is below this
# is one no particle explains: the set has lost the source and is rebuilt from the current
# observation window instead of being updated (a particle on the drift line has P ~ 0.1).
MIN_HIT_EVIDENCE = 1e-6
# Spread of the back-tracked point at the robot itself [m] (MAPIR: 0.1 m).
ROBOT_POINT_SIGMA = 0.1


def drift_offsets(history: np.ndarray, dt: float) -> np.ndarray:
    """``d_k = dt * sum_{j=k}^{M-1} v_j`` [m] for every history entry, shape (M, 2)."""
    h = np.asarray(history, dtype=float).reshape(-1, 2)
    return dt * np.cumsum(h[::-1], axis=0)[::-1]


def history_sigma(history: np.ndarray, sigma_floor: float) -> np.ndarray:
    """Per-axis population std of the history [m/s], floored at ``sigma_floor``; shape (2,)."""
    h = np.asarray(history, dtype=float).reshape(-1, 2)
    return np.maximum(h.std(axis=0), sigma_floor)


def hit_probability(particles: np.ndarray, robot: Point, history: np.ndarray, dt: float,
                    mu: float, sp: float, sigma_floor: float) -> np.ndarray:
    """P(hit | source at each particle) for a robot at ``robot`` [m]; shape (N,).

    Parameters
    ----------
    particles : (N, 2) array
        Candidate source positions [m].
    robot : (x, y)
        Robot position [m].
    history : (M, 2) array
        Mean air velocity of each interval [m/s], oldest first.
    dt : float
        Interval of the history [s].
    mu : float
        Sensor sensitivity [-].
    sp : float
        Effective sensing area (Li et al.'s S_p) [m^2, used as a plain factor].
    sigma_floor : float
        Lower bound of the wind standard deviation [m/s].
    """
    h = np.asarray(history, dtype=float).reshape(-1, 2)
    m = len(h)
    if m == 0:
        return np.zeros(len(particles))
    d = drift_offsets(h, dt)                            # (M, 2)
    tau = (m - np.arange(m)) * dt                       # (M,)
    sx, sy = history_sigma(h, sigma_floor)
    delta = (np.asarray(robot, dtype=float)[None, None, :] - np.asarray(particles)[:, None, :]
             - d[None, :, :])                           # (N, M, 2)
    f = (np.exp(-delta[..., 0] ** 2 / (2 * sx ** 2 * tau))
         * np.exp(-delta[..., 1] ** 2 / (2 * sy ** 2 * tau))
         / (2 * math.pi * sx * sy * tau))
    p_k = np.minimum(mu * sp * f, 1.0)                  # clamp: a probability per release
    p_miss = np.prod(1.0 - p_k, axis=1)
    return 1.0 - p_miss


class WindHistory:
    """Mean air velocity per interval over the last ``length`` intervals (the observation
    window of Li et al.).

    Readings are grouped into intervals of ``dt`` seconds; each interval contributes the mean
    speed times the circular-mean direction of its readings, scaled by (elapsed / dt) so that
    ``v dt`` is the displacement over the real elapsed time.
    """

    def __init__(self, length: int, dt: float):
        self.dt = float(dt)
        self._entries: deque[tuple[float, float]] = deque(maxlen=int(length))
        self._speeds: list[float] = []
        self._angles: list[float] = []
        self._last_push: float | None = None

    def start(self, t: float) -> None:
        self._last_push = float(t)

    def add(self, t: float, readings) -> None:
        """Add anemometer readings; push an entry every ``dt`` of time ``t`` [s]."""
        for r in readings:
            if r.speed > 0:
                self._speeds.append(r.speed)
                self._angles.append(math.atan2(r.v, r.u))    # where the air goes
        if self._last_push is None:
            self._last_push = float(t)
            return
        elapsed = t - self._last_push
        if elapsed < self.dt - 1e-9:
            return
        if self._speeds:
            speed = float(np.mean(self._speeds)) * elapsed / self.dt
            angle = math.atan2(sum(math.sin(a) for a in self._angles),
                               sum(math.cos(a) for a in self._angles))
            self._entries.append((speed * math.cos(angle), speed * math.sin(angle)))
        elif self._entries:
            self._entries.append(self._entries[-1])   # no reading: the wind persists
        self._speeds, self._angles = [], []
        self._last_push = float(t)

    def array(self) -> np.ndarray:
        """The entries [m/s], oldest first, shape (M, 2)."""
        return np.array(self._entries, dtype=float).reshape(-1, 2)

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def full(self) -> bool:
        """The history covers its whole length."""
        return len(self._entries) == self._entries.maxlen


def observation_window_samples(robot: Point, history: np.ndarray, dt: float, n: int,
                               rng: np.random.Generator, is_free: Callable[[Point], bool],
                               sigma_floor: float, max_tries: int | None = None) -> np.ndarray:
    """Up to ``n`` candidate sources drawn from the observation window, none inside obstacles.

    Back-tracking the wind history from the robot gives the points ``q_k = r - d_k`` where a
    puff detected now could have been released ``(M - k) dt`` ago, plus the robot itself.
    A sample picks one of these points uniformly and draws around it with the spread of the
    hit likelihood there (``sigma_k sqrt(tau_k)`` per axis, ``sigma_k`` the std of the
    history from entry k on, floored); only samples with ``is_free`` true are kept.
    """
    h = np.asarray(history, dtype=float).reshape(-1, 2)
    m = len(h)
    centres = [np.asarray(robot, dtype=float)]
    spreads = [np.array([ROBOT_POINT_SIGMA, ROBOT_POINT_SIGMA])]
    if m:
        d = drift_offsets(h, dt)
        for k in range(m):
            tau = (m - k) * dt
            centres.append(np.asarray(robot, dtype=float) - d[k])
            spreads.append(history_sigma(h[k:], sigma_floor) * math.sqrt(tau))
    centres_a, spreads_a = np.array(centres), np.array(spreads)
    out: list[tuple[float, float]] = []
    tries = 0
    limit = max_tries if max_tries is not None else 50 * n
    while len(out) < n and tries < limit:
        batch = max(n - len(out), 16)
        idx = rng.integers(0, len(centres_a), size=batch)
        pts = centres_a[idx] + rng.normal(size=(batch, 2)) * spreads_a[idx]
        for p in pts:
            tries += 1
            pt = (float(p[0]), float(p[1]))
            if is_free(pt):
                out.append(pt)
                if len(out) == n:
                    break
    return np.array(out, dtype=float).reshape(-1, 2)


class ParticleSet:
    """Weighted candidate source positions.

    Attributes
    ----------
    positions : (N, 2) float array [m]
    weights : (N,) float array, summing to 1 (they start at 1/N)
    """

    def __init__(self, positions: np.ndarray):
        self.positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        n = len(self.positions)
        self.weights = np.full(n, 1.0 / n) if n else np.zeros(0)
        self.resamples = 0

    def __len__(self) -> int:
        return len(self.positions)

    def evidence(self, likelihood: np.ndarray) -> float:
        """Probability of the observation under the set: ``sum w * likelihood``."""
        return float(self.weights @ np.asarray(likelihood, dtype=float))

    def update(self, likelihood: np.ndarray) -> bool:
        """Multiply the weights by ``likelihood`` (floored) and normalise; False if the
        result is degenerate (zero or non-finite), in which case the weights are untouched."""
        w = self.weights * np.maximum(np.asarray(likelihood, dtype=float), LIKELIHOOD_FLOOR)
        total = float(np.sum(w))
        if not math.isfinite(total) or total <= 0.0:
            return False
        self.weights = w / total
        return True

    @property
    def n_eff(self) -> float:
        """Effective sample size ``1 / sum w^2``."""
        return float(1.0 / np.sum(self.weights ** 2)) if len(self) else 0.0

    @property
    def mean(self) -> Point:
        """Weighted mean position [m]."""
        m = self.weights @ self.positions
        return (float(m[0]), float(m[1]))

    @property
    def spread(self) -> float:
        """Weighted RMS distance of the particles from their mean [m]."""
        m = self.weights @ self.positions
        d2 = np.sum((self.positions - m) ** 2, axis=1)
        return float(np.sqrt(self.weights @ d2))

    def resample(self, rng: np.random.Generator, fresh: np.ndarray, jitter: float,
                 is_free: Callable[[Point], bool]) -> None:
        """Systematic resampling of ``N - len(fresh)`` particles, each moved by
        N(0, jitter^2) [m] unless that lands in an obstacle, plus the ``fresh`` particles;
        all weights then 1/N."""
        n = len(self)
        n_keep = max(n - len(fresh), 0)
        cdf = np.cumsum(self.weights)
        cdf[-1] = 1.0
        u = (rng.random() + np.arange(n_keep)) / max(n_keep, 1)
        idx = np.searchsorted(cdf, u, side="right")
        idx = np.minimum(idx, n - 1)
        kept = self.positions[idx].copy()
        moved = kept + rng.normal(size=kept.shape) * jitter
        for i in range(n_keep):
            if is_free((float(moved[i, 0]), float(moved[i, 1]))):
                kept[i] = moved[i]
        self.positions = np.vstack([kept, np.asarray(fresh, dtype=float).reshape(-1, 2)])[:n]
        self.weights = np.full(len(self.positions), 1.0 / len(self.positions))
        self.resamples += 1
