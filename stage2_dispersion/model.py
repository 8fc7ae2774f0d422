"""The filament model (Farrell et al. 2002, as in GADEN v3): constants, parameter
conversions and a readable reference statement of one step (:func:`reference_advance`).

Everything here is SI: metres, seconds, pascal, kelvin, moles.  GADEN's cm-based
parameters enter only through :func:`from_gaden`.  The reference is written for clarity
(numpy, one step at a time); the production path is its compiled twin in :mod:`.advance`.
"""

from __future__ import annotations

import math

import numpy as np

from plumebench.formats.grid import INLET, OBSTACLE, OUTLET
from plumebench.formats.windfile import frame_weights
from . import _streams as rng

FREE = 0

#: Universal gas constant [J/(mol K)] = [Pa m^3/(mol K)].
GAS_CONSTANT = 8.314462618
#: One standard atmosphere [Pa].
ATM = 101325.0
#: Gravity [m/s^2], air density [kg/m^3] and dynamic viscosity [kg/(m s)] used by GADEN's
#: buoyancy law (``docs/design.md`` "GADEN filament simulator").
GRAVITY = 9.8
AIR_DENSITY = 1.205
AIR_VISCOSITY = 19e-6


def air_molar_density(temperature: float, pressure: float) -> float:
    """Molar density of air n_air = P / (R T) [mol/m^3].

    Parameters
    ----------
    temperature : float
        Air temperature [K].
    pressure : float
        Air pressure [Pa].
    """
    return pressure / (GAS_CONSTANT * temperature)


def filament_moles(c0_ppm: float, sigma0: float, temperature: float, pressure: float) -> float:
    """Moles of gas in one filament, Q = C0 1e-6 n_air (2 pi)^(3/2) sigma0^3 [mol].

    Parameters
    ----------
    c0_ppm : float
        Concentration at the centre of a new filament [ppm].
    sigma0 : float
        Initial filament width (Gaussian standard deviation) [m].
    temperature : float
        [K].
    pressure : float
        [Pa].
    """
    return c0_ppm * 1e-6 * air_molar_density(temperature, pressure) * (2 * math.pi) ** 1.5 * sigma0 ** 3


def buoyancy_coefficient(specific_gravity: float) -> float:
    """GADEN's buoyancy law as a coefficient [m/s per ppm].

    The vertical velocity of a filament is ``coefficient * C`` with C the filament's current
    centre concentration [ppm] (gaden_core v3: ``g (1 - SG) rho_air C 1e-6 / (18 mu)``).
    This empirical law is GADEN's, kept for compatibility; it is large for light gases
    (methane at 20 ppm rises at 0.31 m/s), which is why it is off by default.

    Parameters
    ----------
    specific_gravity : float
        Gas density relative to air (dimensionless).
    """
    return GRAVITY * (1.0 - specific_gravity) * AIR_DENSITY * 1e-6 / (18.0 * AIR_VISCOSITY)


def eddy_diffusivity_from_step_noise(noise_std: float, dt: float) -> float:
    """Eddy diffusivity K [m^2/s] equivalent to a per-step random displacement.

    A walk with per-axis standard deviation ``noise_std`` [m] every ``dt`` [s] has variance
    growth noise_std^2 / dt per second = 2 K, so K = noise_std^2 / (2 dt).
    """
    if dt <= 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    return noise_std ** 2 / (2.0 * dt)


def from_gaden(filament_initial_std: float = 1.5, filament_growth_gamma: float = 10.0,
               filament_noise_std: float = 0.1, time_step: float = 1.0,
               ppm_filament_center: float = 20.0, num_filaments_sec: float = 100.0,
               temperature: float = 298.0, pressure: float = 1.0) -> dict[str, float]:
    """Convert GADEN filament-simulator parameters to ours (SI).

    Parameters (GADEN's names, units and node defaults)
    ----------
    filament_initial_std : float
        sigma0 [cm].
    filament_growth_gamma : float
        gamma [cm^2/s].
    filament_noise_std : float
        Per-step random displacement per axis [m] (GADEN's comments say cm; the code uses m).
    time_step : float
        GADEN's dt [s], the step the noise was applied at.
    ppm_filament_center : float
        C0 [ppm].
    num_filaments_sec : float
        Release rate [1/s].
    temperature : float
        [K].
    pressure : float
        [atm].

    Returns
    -------
    dict
        ``sigma0`` [m], ``gamma`` [m^2/s], ``eddy_diffusivity`` [m^2/s], ``dt`` [s],
        ``c0_ppm`` [ppm], ``rate`` [1/s], ``temperature`` [K], ``pressure`` [Pa]: the keys of
        our ``[[sources]]`` / ``[dispersion]`` tables.
    """
    return {
        "sigma0": filament_initial_std * 1e-2,
        "gamma": filament_growth_gamma * 1e-4,
        "eddy_diffusivity": eddy_diffusivity_from_step_noise(filament_noise_std, time_step),
        "dt": float(time_step),
        "c0_ppm": float(ppm_filament_center),
        "rate": float(num_filaments_sec),
        "temperature": float(temperature),
        "pressure": pressure * ATM,
    }


# ============================================================================== the model
# A readable statement of the filament model, step by step, in numpy (one step for all
# filaments at a time).  The compiled kernels (:mod:`.advance`, :mod:`.kernels`) are its
# fast twin: tests/stage2 run both on the same state and compare.  Per step k (t = k dt):
#
# 1. Release.  Source s is active when start <= t < stop.  It releases Poisson(rate dt)
#    filaments (count from stream (key 2, k, s)) or, deterministically, the whole part of
#    an accumulator gaining rate dt per step.  Filament j of (k, s) is placed uniformly in
#    the source's shape (point, sphere, box), rejecting points in solid cells, from
#    stream (key 1, k, s, j); it gets the next serial number (uid) and birth step k.
# 2. Velocity.  Wind at the centre (trilinear between cell centres, clamped at the grid's
#    edge, or the containing cell's value; frames blended linearly in time), plus GADEN's
#    buoyancy b C(age) along z, C = c0 (sigma0 / sigma)^3, sigma^2 = sigma0^2 + gamma age.
# 3. Displacement: advective a = u dt, random walk r = sqrt(2 K dt) (z0, z1, z2) with
#    z_a the normals a = 0, 1, 2 of filament uid in step k: from values 2 uid and
#    2 uid + 1 of stream (key 0, k) (:func:`.counter_rng.step_normals`).
# 4. Collisions: the segment is followed face by face; at an obstacle face (or a grid face
#    with boundary "wall") the rest of a slides in the face's plane and the rest of r is
#    mirrored; an outlet cell (or a grid face with boundary "outlet") removes the filament.
# 5. Removed filaments are counted per source; the rest keep their release order.


def _releasable(points, occ, origin, h):
    """Mask of points (n, 3) [m] inside the grid in a free or inlet cell."""
    idx = np.floor((points - origin) / h).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < np.asarray(occ.shape)), axis=1)
    label = np.full(len(points), OBSTACLE, dtype=np.uint8)
    label[inside] = occ[tuple(idx[inside].T)]
    return (label == FREE) | (label == INLET)


def _release_point(key, shape, centre, radius, size, occ, origin, h):
    """Release position from stream ``key``: attempt m uses its uniforms 3m, 3m+1, 3m+2."""
    if shape == "point":
        return centre
    for attempt in range(10_000):
        u = rng.to_uniform_np(rng.stream_np(key, np.arange(3 * attempt, 3 * attempt + 3)))
        if shape == "box":
            p = centre + (u - 0.5) * size
        else:
            q = 2.0 * u - 1.0
            if q @ q > 1.0:
                continue
            p = centre + radius * q
        if _releasable(p[None], occ, origin, h)[0]:
            return p
    raise RuntimeError("no free release position")


def _poisson(key, mean):
    """Poisson(mean) count: the inverse CDF of uniform j of stream ``key`` per part j."""
    from scipy.stats import poisson

    if mean <= 0:
        return 0
    parts = int(math.ceil(mean / rng.POISSON_PART))
    u = rng.to_uniform_np(rng.stream_np(key, np.arange(parts)))
    return int(poisson.ppf(u, mean / parts).sum())


def _wind(p, vel, f0, f1, w, origin, h, trilinear):
    """Wind [m/s] at points p (n, 3) from frames f0, f1 of vel (n_frames, nx, ny, nz, 3)."""
    shape = np.asarray(vel.shape[1:4])

    def frame(f):
        v = vel[f].astype(np.float64)
        if not trilinear:
            idx = np.clip(np.floor((p - origin) / h).astype(np.int64), 0, shape - 1)
            return v[tuple(idx.T)]
        g = (p - origin) / h - 0.5
        i0 = np.floor(g).astype(np.int64)
        frac = g - i0
        u = np.zeros_like(p)
        for corner in np.ndindex(2, 2, 2):
            off = np.array(corner)
            idx = np.clip(i0 + off, 0, shape - 1)
            weight = np.prod(np.where(off == 1, frac, 1 - frac), axis=1)
            u += weight[:, None] * v[tuple(idx.T)]
        return u

    u = frame(f0)
    return u + w * (frame(f1) - u) if w > 0 else u


def _collide(p, a, r, occ, origin, h, boundary_removes):
    """Move points p by a + r through the grid (step 4): (new positions, removed mask)."""
    p, a, r = p.copy(), a.copy(), r.copy()
    shape = np.asarray(occ.shape)
    cell = np.clip(np.floor((p - origin) / h).astype(np.int64), 0, shape - 1)
    removed = np.zeros(len(p), dtype=bool)
    active = np.arange(len(p))
    for _ in range(256):
        if active.size == 0:
            break
        d = a[active] + r[active]
        with np.errstate(divide="ignore", invalid="ignore"):
            face = np.where(d > 0, origin + (cell[active] + 1) * h, origin + cell[active] * h)
            s = np.where(d != 0, (face - p[active]) / d, np.inf)
        s = np.maximum(s, 0.0)
        axis = np.argmin(s, axis=1)
        rows = np.arange(len(active))
        s_min = s[rows, axis]
        done = s_min >= 1.0
        p[active[done]] += d[done]
        go = ~done
        act, axis, s_min, d = active[go], axis[go], s_min[go], d[go]
        step = np.where(d[np.arange(len(act)), axis] > 0, 1, -1)
        nxt = cell[act].copy()
        nxt[np.arange(len(act)), axis] += step
        outside = np.any((nxt < 0) | (nxt >= shape), axis=1)
        label = np.where(outside, OBSTACLE, occ[tuple(np.clip(nxt, 0, shape - 1).T)])
        gone = (label == OUTLET) | (outside & boundary_removes)
        removed[act[gone]] = True
        keep = ~gone
        act, axis, s_min, d, step, label = act[keep], axis[keep], s_min[keep], d[keep], step[keep], label[keep]
        p[act] += s_min[:, None] * d
        a[act] *= (1.0 - s_min)[:, None]
        r[act] *= (1.0 - s_min)[:, None]
        wall = label == OBSTACLE
        a[act[wall], axis[wall]] = 0.0  # slide
        r[act[wall], axis[wall]] *= -1.0  # reflect
        cell[act[~wall], axis[~wall]] += step[~wall]
        active = act
    eps = 1e-7 * h
    lo = origin + cell * h
    return np.minimum(np.maximum(p, lo + eps), lo + h - eps), removed


def reference_advance(sim, state: dict, n_steps: int) -> dict:
    """Advance a :meth:`Simulation.get_state` state by ``n_steps`` steps with the model above,
    using ``sim``'s parameters, wind and stream keys; returns the new state (same keys)."""
    from .counter_rng import step_normals_of  # numba: the reference loads it only when run

    st = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in state.items()}
    src_t, flow, phys, keys = sim.source_table, sim.flow, sim.physics, sim.stream_keys
    dt, origin, h = phys.dt, flow.origin, flow.h
    mode = "nearest" if sim.config.time_interpolation == "nearest" else "linear"
    for _ in range(n_steps):
        k = st["step_index"]
        t = k * dt
        new = []
        for s in range(len(src_t.rate)):  # 1. release
            if not (src_t.start[s] - 1e-9 * dt <= t < src_t.stop[s] - 1e-9 * dt):
                continue
            if src_t.poisson:
                count = _poisson(rng.stream_np(rng.stream_np(keys[2], k), s), src_t.rate[s] * dt)
            else:
                st["accumulator"][s] += src_t.rate[s] * dt
                count = int(math.floor(st["accumulator"][s] + 1e-9))
                st["accumulator"][s] -= count
            shape = ("point", "sphere", "box")[src_t.shape[s]]
            key_src = rng.stream_np(rng.stream_np(keys[1], k), s)
            for j in range(count):
                new.append((_release_point(rng.stream_np(key_src, j), shape, src_t.centre[s], src_t.radius[s],
                                           src_t.size[s], flow.occ, origin, h), s))
            st["released_count"][s] += count
        if new:
            first_uid = int(st["released_count"].sum()) - len(new)
            st["pos"] = np.concatenate([st["pos"].reshape(-1, 3), np.array([p for p, _ in new])])
            st["birth_step"] = np.concatenate([st["birth_step"], np.full(len(new), k, dtype=np.int64)])
            st["src"] = np.concatenate([st["src"], np.array([s for _, s in new], dtype=np.int32)])
            st["uid"] = np.concatenate([st["uid"], first_uid + np.arange(len(new), dtype=np.int64)])
        f0, f1, w = frame_weights(t, flow.vel.shape[0], sim.frame_interval, sim.loop, mode)
        u = _wind(st["pos"], flow.vel, f0, f1, w, origin, h, flow.trilinear)  # 2. velocity
        s_idx = st["src"].astype(np.int64)
        if np.any(phys.buoy_coef != 0):
            sig2 = phys.sigma0[s_idx] ** 2 + phys.gamma * ((k - st["birth_step"]) * dt)
            u[:, 2] += phys.buoy_coef[s_idx] * phys.c0[s_idx] * phys.sigma0[s_idx] ** 3 / sig2 ** 1.5
        r = np.zeros_like(u)  # 3. displacement
        if phys.walk_std > 0:
            step_key = np.uint64(rng.stream_np(keys[0], k))
            r = phys.walk_std * step_normals_of(step_key, st["uid"].astype(np.uint64))
        st["pos"], removed = _collide(st["pos"], u * dt, r, flow.occ, origin, h, flow.boundary_removes)  # 4.
        st["removed_count"] += np.bincount(s_idx[removed], minlength=len(src_t.rate))  # 5.
        for name in ("pos", "birth_step", "src", "uid"):
            st[name] = st[name][~removed]
        st["step_index"] = k + 1
    return st
