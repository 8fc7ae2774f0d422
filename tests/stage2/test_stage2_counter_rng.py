"""The counter-based streams of the filament model: SplitMix64's published outputs, the
numba/numpy twins, and the statistics of the uniforms, normals and Poisson counts."""

import numba
import numpy as np
import pytest
from scipy import stats

from plumebench.stage2_dispersion import counter_rng as cr


def test_stream_is_splitmix64():
    # Vigna's splitmix64.c seeded with 0 and with 1234567 (published first outputs).
    assert [int(cr.stream_np(0, i)) for i in range(3)] == [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4,
                                                            0x06C45D188009454F]
    assert int(cr.stream_np(1234567, 0)) == 6457827717110365317
    for key, i in ((0, 0), (2 ** 64 - 1, 5), (123456789, 2 ** 40)):
        assert int(cr.stream(np.uint64(key), i)) == int(cr.stream_np(key, i))


def test_keys_come_from_the_seeded_generator():
    a = cr.keys_from_generator(np.random.default_rng(3))
    assert a.dtype == np.uint64 and len(set(a.tolist())) == cr.N_KEYS
    assert np.array_equal(a, cr.keys_from_generator(np.random.default_rng(3)))
    assert not np.array_equal(a, cr.keys_from_generator(np.random.default_rng(4)))


def test_uniforms_are_uniform_and_independent_across_nearby_addresses():
    # Values of neighbouring streams (consecutive steps, filaments) are what the model uses
    # together: no correlation between them, and each set is uniform on (0, 1).
    step_keys = cr.stream_np(np.uint64(99), np.arange(4, dtype=np.uint64))
    fil = cr.stream_np(step_keys[:, None], np.arange(50_000, dtype=np.uint64)[None, :])
    u = cr.to_uniform_np(cr.stream_np(fil[..., None], np.arange(3, dtype=np.uint64)))  # (step, filament, axis)
    assert 0 < u.min() and u.max() < 1
    assert stats.kstest(u.ravel(), "uniform").pvalue > 1e-3
    flat = u.reshape(-1, 3)  # 200,000 rows: a correlation's standard error is 0.0022
    assert np.abs(np.corrcoef(flat.T) - np.eye(3)).max() < 0.012  # the axes of one filament-step
    # consecutive filaments and consecutive steps (standard error 0.0045)
    assert abs(np.corrcoef(u[0, :-1, 0], u[0, 1:, 0])[0, 1]) < 0.025
    assert abs(np.corrcoef(u[0, :, 0], u[1, :, 0])[0, 1]) < 0.025


def test_normals_have_the_standard_normal_law():
    # as the model draws them: three per filament, filaments 0..n of two steps' streams
    uids = np.arange(200_000, dtype=np.uint64)
    z = np.concatenate([cr.step_normals_of(np.uint64(cr.stream_np(7, k)), uids) for k in range(2)])
    flat = z.ravel()
    assert stats.kstest(flat, "norm").pvalue > 1e-3
    assert abs(flat.mean()) < 5 / np.sqrt(flat.size) and abs(flat.var() - 1) < 5 * np.sqrt(2 / flat.size)
    assert abs(stats.skew(flat)) < 0.02 and abs(stats.kurtosis(flat)) < 0.04
    # the tail beyond the ziggurat's base (3.44) and the wedges are drawn too
    for cut in (2.0, 3.0, 3.442619855899, 4.0):
        expected = 2 * stats.norm.sf(cut) * flat.size
        assert abs((np.abs(flat) > cut).sum() - expected) < 5 * np.sqrt(expected) + 3
    assert np.abs(np.corrcoef(z.T) - np.eye(3)).max() < 0.01  # the three axes are independent


@numba.njit
def _poisson_counts(key, mean, n):
    out = np.empty(n, dtype=np.int64)
    for i in range(n):
        out[i] = cr.poisson_count(cr.stream(key, i), mean)
    return out


@pytest.mark.parametrize("mean", [0.05, 3.0, 100.0, 1000.0])
def test_poisson_counts_follow_the_poisson_law(mean):
    counts = _poisson_counts(np.uint64(11), mean, 100_000)
    assert abs(counts.mean() - mean) < 5 * np.sqrt(mean / counts.size)
    assert abs(counts.var() / mean - 1) < 0.03
    lo, hi = stats.poisson.ppf([1e-4, 1 - 1e-4], mean)
    values = np.arange(lo, hi + 1)
    observed = np.array([(counts == v).sum() for v in values])
    expected = stats.poisson.pmf(values, mean) * counts.size
    keep = expected > 20
    chi2 = (((observed - expected) ** 2 / expected)[keep]).sum()
    assert stats.chi2.sf(chi2, keep.sum() - 1) > 1e-4
    # inversion: for one part, the count is the CDF's inverse at the stream's uniform
    if mean <= cr.POISSON_PART:
        u = cr.to_uniform_np(cr.stream_np(cr.stream_np(np.uint64(11), np.arange(2000, dtype=np.uint64)), 0))
        np.testing.assert_array_equal(counts[:2000], stats.poisson.ppf(u, mean))


def test_the_compiled_core_draws_the_same_bits_as_the_numba_streams():
    # The stage 2 core (C) and counter_rng (numba, used by the reference model) are two
    # statements of one generator: every normal, the ziggurat's rare wedge and tail draws
    # included, and every Poisson count must be the same double / integer.
    from plumebench.stage2_dispersion import kernels

    uids = np.concatenate([np.arange(100_000, dtype=np.uint64), np.array([2 ** 62, 2 ** 63 - 1], dtype=np.uint64)])
    for step_key in (np.uint64(0), cr.stream_np(5, 17), np.uint64(2 ** 64 - 1)):
        a = kernels.step_normals_of(step_key, uids)
        b = cr.step_normals_of(np.uint64(step_key), uids)
        assert a.tobytes() == b.tobytes()
        assert (np.abs(a) > 3.442619855899).sum() > 10  # the tail path was taken
    for mean in (0.0, 0.05, 3.0, 100.0, 256.0, 1000.0):
        for key in range(200):
            k = cr.stream_np(9, key)
            assert kernels.poisson_count(k, mean) == cr.poisson_count(np.uint64(k), mean)
