"""The constants of the counter-based streams, with no compiled code: the run's stream keys,
SplitMix64's constants and the ziggurat tables.

Shared by :mod:`.counter_rng` (the numba statement of the streams, used by the reference
model and the tests) and the compiled core (``_filament_core.c``, which gets the tables
from here so both use the very same doubles); importing it loads neither.
"""

from __future__ import annotations

import math

import numpy as np

GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # 2^64 / golden ratio, SplitMix64's increment
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_ONE = np.uint64(1)
_TO_UNIT = 2.0 ** -53
POISSON_PART = 256.0  # largest mean inverted in one piece (exp(-256) = 7e-112: no underflow)

#: Purposes of the three keys of a run (index into the key array).
KEY_NOISE, KEY_RELEASE_POSITION, KEY_RELEASE_COUNT = 0, 1, 2
N_KEYS = 3


def keys_from_generator(rng: np.random.Generator) -> np.ndarray:
    """The run's stream keys (uint64, :data:`N_KEYS`), drawn from its seeded Generator."""
    return rng.integers(0, 2 ** 64, size=N_KEYS, dtype=np.uint64, endpoint=False)


def _ziggurat_tables(layers: int = 128, r: float = 3.442619855899, v: float = 9.91256303526217e-3):
    """Layer edges x[0..layers] and ratios x[i+1] / x[i] of the normal ziggurat (Marsaglia &
    Tsang 2000, in Doornik's 2005 "ZIGNOR" form): every layer has area ``v``; layer 0 is
    the base strip with the tail beyond ``r``."""
    x = np.zeros(layers + 1)
    f = math.exp(-0.5 * r * r)
    x[0], x[1] = v / f, r
    for i in range(2, layers):
        x[i] = math.sqrt(-2.0 * math.log(v / x[i - 1] + f))
        f = math.exp(-0.5 * x[i] * x[i])
    return x, x[1:] / x[:-1], r


_ZIG_X, _ZIG_RATIO, _ZIG_R = _ziggurat_tables()


# ----------------------------------------------------------------------------- numpy twins
def mix64_np(z: np.ndarray) -> np.ndarray:
    """:func:`.counter_rng.mix64` on a uint64 array."""
    z = np.asarray(z, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = (z ^ (z >> _S30)) * _M1
        z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def stream_np(key, i) -> np.ndarray:
    """:func:`.counter_rng.stream` on arrays (broadcast): output ``i`` of the stream seeded with ``key``."""
    key = np.asarray(key, dtype=np.uint64)
    i = np.asarray(i, dtype=np.uint64)
    with np.errstate(over="ignore"):
        return mix64_np(key + (i + _ONE) * GOLDEN)


def to_uniform_np(bits) -> np.ndarray:
    """:func:`.counter_rng.to_uniform` on a uint64 array."""
    return ((np.asarray(bits, dtype=np.uint64) >> _S11).astype(np.float64) + 0.5) * _TO_UNIT
