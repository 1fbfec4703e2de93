"""bonevat.kernels.linear: the fused blends the compiled decoder and verify's chain share equal, bit for
bit, the blend summed into an accumulator and applied after it.

Both evaluate M = ((0 + w₀M₀) + w₁M₁) + … entry by entry and then row · (x, y, z) (+ c) left to
right, each operation rounded once in the tables' dtype (no fused multiply-add: bonevat.jit compiles
without fastmath), so the comparison is exact. numpy's elementwise operations below perform the same
operations in the same order, one array at a time: the specification of the kernels' order. Counts of
1 to 4 influences take the fused path, 0, 5 and 6 the accumulator.
"""

from __future__ import annotations

import numpy as np
import pytest

from bonevat.kernels.linear import skin_point, skin_vector


def _numpy_order(tab, bones, weights, point):
    acc = np.zeros(tab.shape[1:], tab.dtype)
    for b, w in zip(bones, weights, strict=True):
        acc = acc + w * tab[b]
    c = tab.shape[1] // 3
    rows = [acc[c * i] * point[0] + acc[c * i + 1] * point[1] + acc[c * i + 2] * point[2] for i in range(3)]
    return np.stack([r + acc[c * i + 3] if c == 4 else r for i, r in enumerate(rows)])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("rows", [12, 9])
def test_fused_blends_equal_the_accumulated_blend_bit_for_bit(dtype, rows):
    rng = np.random.default_rng(7)
    times, bones = 37, 8
    tab = rng.normal(size=(bones, rows, times)).astype(dtype)
    point = rng.normal(size=3).astype(dtype)
    kernel = skin_point if rows == 12 else skin_vector
    for n in range(7):
        nzb = rng.permutation(bones)[:6].astype(np.int64)
        nzw = rng.uniform(0.05, 1.0, size=6).astype(dtype)
        out = np.empty((3, times), dtype)
        kernel(tab, nzb, nzw, n, point[0], point[1], point[2], np.empty((rows, times), dtype), out)
        want = _numpy_order(tab, nzb[:n], nzw[:n], point)
        assert want.dtype == dtype
        np.testing.assert_array_equal(out, want, err_msg=f"{n} influences")
        assert n == 0 or np.abs(out).max() > 0.1  # not a blend of nothing
