"""Statistics of error samples that arrive in chunks, equal to those of all the samples at once.

verify measures every vertex at every sampled time; holding all those errors at once would take
memory proportional to vertices × times. These reducers take them a chunk of times at a time and
keep only what each reported figure needs: a running maximum, a sum for the mean, and for the 99th
percentile the largest 1% of the samples seen so far, which is all that np.percentile's linear
interpolation reads when the sample count is known in advance.
"""

from __future__ import annotations

import math

import numpy as np

from bonevat.jit import use_kernels
from bonevat.kernels.select import copy_above


def percentile_rank(count: int, q: float) -> tuple[int, float]:
    """Where np.percentile(x, q) (method 'linear') reads a sorted sample of ``count`` values:
    the 0-based rank of the lower neighbour and the interpolation weight towards the next one."""
    virtual = (count - 1) * np.true_divide(q, 100)
    if virtual >= count - 1:  # numpy then reads the largest value alone
        return count - 1, 0.0
    low = int(np.floor(virtual))
    return low, float(virtual - low)


def lerp(a: float, b: float, t: float) -> float:
    """a + (b − a) t evaluated as np.percentile does (from b's side when t ≥ ½), so the result is
    bit-identical to it."""
    a, b, t = np.float64(a), np.float64(b), np.float64(t)
    diff = b - a
    return float(b - diff * (1 - t) if t >= 0.5 else a + diff * t)


class SampleStats:
    """Max, mean and one exact percentile of ``count`` samples added in any number of chunks.

    The percentile equals np.percentile over all the samples (method 'linear'), bit for bit: it
    needs the two sorted samples around rank (count − 1) · q / 100, and for q = 99 those lie among
    the largest ``count − rank`` samples, about 1% of them, which is what this keeps (as float64;
    NaN makes every figure NaN, as numpy's). max is exact; the mean sums each chunk with numpy
    (pairwise) and the chunk sums exactly (math.fsum), so it differs from np.mean of the whole by
    float rounding only, ~log2(chunk size) ulps.

    divisor : the same figures are also given for the samples divided by it (errors relative to a
    mesh's diagonal), computed as numpy computes them over ``values / divisor``: the division is
    monotonic, so the maximum and the percentile's neighbours are those of the samples, divided.

    means : False where no mean is read: the chunks are then not summed (:meth:`mean` refuses).
    """

    def __init__(self, count: int, q: float = 99.0, divisor: float = 1.0, means: bool = True):
        if count < 1:
            raise ValueError("SampleStats needs at least one sample")
        self.count = count
        self.rank, self.weight = percentile_rank(count, q)
        self.keep = count - self.rank  # the largest `keep` samples hold both neighbours
        self.seen = 0
        self.max = -math.inf
        self.nan = False
        self.divisor = divisor
        self.means = means
        self._scaled = np.empty(0)  # room for a chunk divided by the divisor, kept between chunks
        self._sums: list[float] = []
        self._scaled_sums: list[float] = []
        self._kept = np.empty(0)  # the candidates for the largest `keep`, in _kept[:_count]
        self._count = 0
        self._floor = -math.inf  # the smallest of `keep` samples seen: nothing below it matters

    @property
    def _top(self) -> np.ndarray:
        return self._kept[: self._count]

    def add(self, values: np.ndarray, maximum: float | None = None) -> None:
        """Add a chunk of samples (any shape); ``maximum``, where the caller has it, is their largest
        as ``values.max()`` gives it (NaN if any is NaN)."""
        flat = np.asarray(values, dtype=np.float64).ravel()
        if not flat.size:
            return
        self.seen += flat.size
        if self.seen > self.count:
            raise ValueError(f"more than the {self.count} samples announced")
        if self.means:
            self._sums.append(float(np.sum(flat)))
            if self.divisor != 1.0:
                if len(self._scaled) < flat.size:
                    self._scaled = np.empty(flat.size)
                scaled = self._scaled[: flat.size]
                np.divide(flat, self.divisor, out=scaled)  # flat / divisor, into memory kept
                self._scaled_sums.append(float(np.sum(scaled)))
                if self.seen == self.count:  # the last chunk: no more room needed
                    self._scaled = np.empty(0)
        high = float(flat.max()) if maximum is None else float(maximum)
        if math.isnan(high):
            self.nan = True
            return
        self.max = max(self.max, high)
        # a sample equal to the floor changes no order statistic among the largest `keep`
        if self._floor > -math.inf and use_kernels(flat.size):
            end = self._copy_above(flat)
        else:
            cand = flat[flat > self._floor] if self._floor > -math.inf else flat
            end = self._count + len(cand)
            self._room(end)
            self._kept[self._count : end] = cand
        self._count = end
        if end > 2 * self.keep:  # prune now and then: amortised linear time
            top = self._top
            top.partition(end - self.keep)
            self._kept[: self.keep] = top[end - self.keep :]
            self._count = self.keep
            self._floor = float(self._top.min())

    def _room(self, end: int) -> None:
        """Make _kept hold at least ``end`` samples (kept ones copied)."""
        if end > len(self._kept):
            grown = np.empty(max(end, 2 * self.keep + 1, 2 * len(self._kept)))
            grown[: self._count] = self._top
            self._kept = grown

    def _copy_above(self, flat: np.ndarray) -> int:
        """The samples of flat above the floor appended to _kept in their order, as
        ``flat[flat > floor]`` (:func:`bonevat.kernels.select.copy_above`, one pass); the new count.
        _kept grows as the numpy path grows it, when the candidates so far fill it."""
        start, end = 0, self._count
        self._room(end + 1)
        while True:
            start, end = copy_above(flat, self._floor, start, self._kept, end)
            if start == len(flat):
                return end
            self._count = end
            self._room(end + 1)

    def mean(self, scaled: bool = False) -> float:
        """Mean of the samples (scaled: of the samples divided by ``divisor``)."""
        self._check()
        if not self.means:
            raise ValueError("this SampleStats keeps no sums (means=False)")
        sums = self._scaled_sums if scaled and self.divisor != 1.0 else self._sums
        return math.fsum(sums) / self.count

    def percentile(self, scaled: bool = False) -> float:
        """The percentile given at construction, as np.percentile over every sample added (scaled:
        over the samples divided by ``divisor``)."""
        self._check()
        if self.nan:
            return math.nan
        d = self.divisor if scaled else 1.0
        top = self._top
        first = len(top) - self.keep  # sorted position of rank `self.rank` within `top`
        if self.weight == 0.0:
            return float(np.partition(top, first)[first] / d)
        part = np.partition(top, [first, first + 1])
        return lerp(part[first] / d, part[first + 1] / d, self.weight)

    def maximum(self, scaled: bool = False) -> float:
        """Largest sample (scaled: divided by ``divisor``)."""
        self._check()
        if self.nan:
            return math.nan
        return float(np.float64(self.max) / (self.divisor if scaled else 1.0))

    def _check(self) -> None:
        if self.seen != self.count:
            raise ValueError(f"{self.seen} of the {self.count} samples announced were added")
