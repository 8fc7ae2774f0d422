"""Counter-based random numbers for the filament model: SplitMix64 streams addressed by keys.

Why counter-based: the random numbers of a filament step are a pure function of
``(key, step, filament id, axis)``, so the compiled update draws them itself, inside its
parallel loop, and the result does not depend on how the filaments are split into chunks,
on the number of threads, on where a run is interrupted and resumed, or on how many steps
one call advances.  Nothing but three 64-bit keys needs to be stored in a checkpoint.

The generator: ``stream(k, i) = mix64(k + (i + 1) * GOLDEN)`` is output ``i`` (from 0) of
SplitMix64 (Steele, Lea & Flood, "Fast splittable pseudorandom number generators",
OOPSLA 2014; the variant of ``java.util.SplittableRandom`` and Vigna's ``splitmix64.c``),
whose output sequence passes BigCrush.  Streams are nested: a value is
``stream(stream(stream(key, a), b), c)``: output c of the SplitMix64 seeded by output b
of the one seeded by output a of the one seeded by the key (a tree of streams, as in
splittable generators).  Two different addresses give independent-looking values unless
two 64-bit seeds collide, a chance of about m^2 / 2^65 for m seeds in use (1e-5 for a
billion filament-steps).

The keys come from the run's seeded ``numpy.random.Generator`` (the project rule that every
random draw comes from one): :func:`keys_from_generator` draws them with
``Generator.integers``.

Conversions: a uniform in the open interval (0, 1) from the top 53 bits (never 0 or 1);
a standard normal by the ziggurat method (Marsaglia & Tsang 2000, 128 layers as in
Doornik 2005; measured 3x faster than inverting the CDF) from half a stream value (7 bits
pick the layer, 25 the signed uniform; two values give a filament-step's three normals,
measured 30 % faster than a value per normal); a Poisson count by inversion of its CDF (sequential search), summed
over parts of mean <= :data:`POISSON_PART` so ``exp(-mean)`` never underflows.  The
stream functions have numpy twins (arrays) for the reference model in
:mod:`plumebench.stage2_dispersion.model` and the tests.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._streams import (  # noqa: F401  (re-exported: the stream constants and keys)
    _M1, _M2, _ONE, _S11, _S27, _S30, _S31, _TO_UNIT, _ZIG_R, _ZIG_RATIO, _ZIG_X, GOLDEN, KEY_NOISE,
    KEY_RELEASE_COUNT, KEY_RELEASE_POSITION, N_KEYS, POISSON_PART, keys_from_generator, mix64_np, stream_np,
    to_uniform_np)


# ----------------------------------------------------------------------------- numba
@numba.njit(cache=True, inline="always")
def mix64(z):
    """SplitMix64's output function (a bijection of uint64)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@numba.njit(cache=True, inline="always")
def stream(key, i):
    """Output ``i`` (uint64, counted from 0) of the SplitMix64 stream seeded with ``key``."""
    return mix64(key + (np.uint64(i) + _ONE) * GOLDEN)


@numba.njit(cache=True, inline="always")
def to_uniform(bits):
    """A uint64 as a uniform double in (0, 1): (top 53 bits + 1/2) 2^-53."""
    return (np.float64(bits >> _S11) + 0.5) * _TO_UNIT


_ZIG_MASK = np.uint64(127)


@numba.njit(cache=True, error_model="numpy")
def _normal_rare(key, first, u, i):
    """The ~1.2 % of :func:`normal32` that falls outside a layer's rectangle: the wedge test
    or the tail, with further uniforms from ``stream(key, first + 3 m)``, m = 1, 2, ..."""
    m = 1
    while True:
        if i == 0:  # tail beyond R (Marsaglia 1964)
            while True:
                x = math.log(to_uniform(stream(key, first + 3 * m))) / _ZIG_R
                y = math.log(to_uniform(stream(key, first + 3 * m + 3)))
                m += 2
                if -2.0 * y >= x * x:
                    return x - _ZIG_R if u < 0.0 else _ZIG_R - x
        x = u * _ZIG_X[i]
        f0 = math.exp(-0.5 * (_ZIG_X[i] * _ZIG_X[i] - x * x))
        f1 = math.exp(-0.5 * (_ZIG_X[i + 1] * _ZIG_X[i + 1] - x * x))
        if f1 + to_uniform(stream(key, first + 3 * m)) * (f0 - f1) < 1.0:
            return x
        bits = stream(key, first + 3 * m + 3)
        m += 2
        u = 2.0 * to_uniform(bits) - 1.0
        i = int(bits & _ZIG_MASK)
        if abs(u) < _ZIG_RATIO[i]:
            return u * _ZIG_X[i]


_LOW7, _SHIFT7, _SHIFT32 = np.uint64(127), np.uint64(7), np.uint64(32)
_LOW32 = np.uint64(0xFFFFFFFF)
_TO_SIGNED25 = 2.0 ** -24  # (w >> 7) in [0, 2^25): u = ((w >> 7) + 1/2) 2^-24 - 1 in (-1, 1)


@numba.njit(cache=True, inline="always", error_model="numpy")
def normal32(word, key, a):
    """A standard normal from a 32-bit ``word`` (ziggurat, 128 layers): its low 7 bits pick
    the layer, the other 25 a signed uniform (~99 % of the time that is all); else the wedge
    or tail test draws values ``a + 3, a + 6, ...`` of stream ``key``."""
    i = int(word & _LOW7)
    u = (np.float64(word >> _SHIFT7) + 0.5) * _TO_SIGNED25 - 1.0
    if abs(u) < _ZIG_RATIO[i]:
        return u * _ZIG_X[i]
    return _normal_rare(key, a, u, i)


@numba.njit(cache=True, inline="always", error_model="numpy")
def step_normals(step_key, uid):
    """The three standard normals of filament ``uid`` (uint64) in the step whose noise
    key is ``step_key``: words 0 and 1 of the filament are outputs 2 uid and 2 uid + 1 of
    that step's stream; normal 0 is the low half of word 0, normal 1 its high half,
    normal 2 the low half of word 1 (two stream values per filament-step)."""
    w0 = stream(step_key, np.uint64(2) * uid)
    w1 = stream(step_key, np.uint64(2) * uid + _ONE)
    return (normal32(w0 & _LOW32, w0, 0), normal32(w0 >> _SHIFT32, w0, 1), normal32(w1 & _LOW32, w1, 2))


@numba.njit(cache=True, error_model="numpy")
def step_normals_of(step_key, uids):
    """:func:`step_normals` of each filament in ``uids`` (uint64 array): (n, 3); for the
    reference model and the tests."""
    out = np.empty((uids.shape[0], 3))
    for n in range(uids.shape[0]):
        out[n, 0], out[n, 1], out[n, 2] = step_normals(step_key, uids[n])
    return out


@numba.njit(cache=True, inline="always", error_model="numpy")
def poisson_from_uniform(u, mean):
    """Smallest k with P(K <= k) >= u for K ~ Poisson(``mean`` <= POISSON_PART)."""
    p = math.exp(-mean)
    cdf = p
    k = 0
    while u > cdf and k < 100000:
        k += 1
        p *= mean / k
        cdf += p
        if p == 0.0 and k > mean:  # u within rounding of 1: the CDF has stopped growing
            break
    return k


@numba.njit(cache=True, error_model="numpy")
def poisson_count(key, mean):
    """A Poisson(``mean``) count from stream ``key``: the sum over parts of mean <= POISSON_PART,
    part j inverted from ``stream(key, j)``."""
    if mean <= 0.0:
        return 0
    parts = int(math.ceil(mean / POISSON_PART))
    total = 0
    for j in range(parts):
        total += poisson_from_uniform(to_uniform(stream(key, j)), mean / parts)
    return total
