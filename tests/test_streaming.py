"""Statistics streamed in chunks against numpy over all the samples at once."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bonevat.streaming import SampleStats, percentile_rank

#: A sum of n non-negative float64 values, pairwise (numpy) or exact then rounded (fsum of chunk
#: sums), is within log2(n) + 1 rounding steps of the true sum, relative; two such sums are within
#: twice that of each other. n ≤ 2**20 here.
MEAN_REL = 2 * 21 * np.finfo(np.float64).eps


def _chunks(x: np.ndarray, rng) -> list[np.ndarray]:
    out, i = [], 0
    while i < len(x):
        n = int(rng.integers(1, 500))
        out.append(x[i : i + n])
        i += n
    return out


def _samples(kind: str, n: int, rng) -> np.ndarray:
    if kind == "uniform":
        return rng.random(n)
    if kind == "ties":
        return rng.integers(0, 4, n).astype(float)
    if kind == "heavy tail":
        return rng.lognormal(0.0, 4.0, n)
    return np.full(n, 0.25)


@pytest.mark.parametrize("kind", ["uniform", "ties", "heavy tail", "constant"])
def test_chunked_figures_equal_numpy_over_all_samples(kind):
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(1, 4000))
        x = _samples(kind, n, rng)
        diag = float(rng.uniform(0.1, 3.0))
        s = SampleStats(n, divisor=diag)
        for c in _chunks(x, rng):
            s.add(c.reshape(-1, 1) if len(c) % 2 else c)  # any shape
        assert s.percentile() == np.percentile(x, 99)
        assert s.percentile(scaled=True) == np.percentile(x / diag, 99)
        assert s.maximum() == x.max() and s.maximum(scaled=True) == (x / diag).max()
        assert math.isclose(s.mean(), x.mean(), rel_tol=MEAN_REL)
        assert math.isclose(s.mean(scaled=True), (x / diag).mean(), rel_tol=MEAN_REL)


def test_without_means_the_other_figures_are_the_same():
    """means=False (verify's velocity errors, whose mean no report reads) skips the sums only: the
    maxima and percentiles equal a SampleStats with means over the same chunks, and mean() refuses
    rather than answer from no sums."""
    rng = np.random.default_rng(3)
    x = rng.lognormal(0.0, 2.0, 20_000)
    both, bare = SampleStats(len(x), divisor=1.7), SampleStats(len(x), divisor=1.7, means=False)
    for c in _chunks(x, rng):
        both.add(c)
        bare.add(c)
    for scaled in (False, True):
        y = x / 1.7 if scaled else x
        assert bare.maximum(scaled) == both.maximum(scaled) == y.max()
        assert bare.percentile(scaled) == both.percentile(scaled) == np.percentile(y, 99)
    with pytest.raises(ValueError):
        bare.mean()


def test_it_keeps_about_the_largest_percent():
    rng = np.random.default_rng(1)
    n = 100_000
    s = SampleStats(n)
    for c in np.array_split(rng.random(n), 50):
        s.add(c)
        # what is kept never exceeds twice the samples the percentile reads, plus one chunk
        assert len(s._top) <= 2 * s.keep + len(c)
    rank, _ = percentile_rank(n, 99)
    assert s.keep == n - rank <= n // 100 + 1


def test_nan_propagates_and_counts_are_checked():
    s = SampleStats(3)
    s.add(np.array([1.0, np.nan]))
    with pytest.raises(ValueError):
        s.percentile()  # one sample still missing
    s.add(np.array([2.0]))
    assert math.isnan(s.percentile()) and math.isnan(s.maximum())
    with pytest.raises(ValueError):
        s.add(np.array([3.0]))


@pytest.mark.parametrize("kind", ["uniform", "rising"])
def test_the_compiled_candidate_copy_keeps_what_numpys_mask_keeps(kind, monkeypatch):
    """SampleStats' candidates above the floor copied by the compiled kernel (forced on) against
    numpy's ``flat[flat > floor]`` (forced off): the same kept samples in the same order after every
    chunk, and the same percentile, max and mean. "rising" puts every sample of a chunk above the
    floor, so the candidates overflow the room kept and the copy resumes after growing it."""
    rng = np.random.default_rng(21)
    n = 60_000
    x = rng.random(n) if kind == "uniform" else np.sort(rng.random(n))
    x[rng.integers(0, n, 40)] = 0.5  # ties at the floor's level
    chunks = _chunks(x, rng)
    runs = {}
    for forced in ("0", "1"):
        monkeypatch.setenv("BONEVAT_KERNELS", forced)
        s = SampleStats(n, q=90.0)
        tops = []
        for c in chunks:
            s.add(c)
            tops.append(s._top.copy())
        runs[forced] = (s, tops)
    (a, ta), (b, tb) = runs["0"], runs["1"]
    for u, v in zip(ta, tb, strict=True):
        assert u.tobytes() == v.tobytes()
    assert (a.percentile(), a.maximum(), a.mean()) == (b.percentile(), b.maximum(), b.mean())
    assert a.percentile() == np.percentile(x, 90.0)
