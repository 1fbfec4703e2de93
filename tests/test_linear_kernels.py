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


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_positions_and_normals_from_one_blend_equal_the_two_blends(dtype):
    """skin_point_normal's normal is the blend of the tables' 3×3 parts applied to n: each entry the
    same sum as skin_vector forms from a table of those parts, so the same bits; and the decoder's
    kernel gives the same positions and normals whether it shares the blend or forms two."""
    from bonevat.kernels.linear import linear_kernel, skin_point_normal

    rng = np.random.default_rng(11)
    times, bones = 29, 8
    tab = rng.normal(size=(bones, 12, times)).astype(dtype)
    parts = np.ascontiguousarray(tab.reshape(bones, 3, 4, times)[:, :, :3].reshape(bones, 9, times))
    point, normal = rng.normal(size=3).astype(dtype), rng.normal(size=3).astype(dtype)
    for n in range(7):
        nzb = rng.permutation(bones)[:6].astype(np.int64)
        nzw = rng.uniform(0.05, 1.0, size=6).astype(dtype)
        out, nout = np.empty((3, times), dtype), np.empty((3, times), dtype)
        skin_point_normal(tab, nzb, nzw, n, *point, *normal, np.empty((12, times), dtype), out, nout)
        np.testing.assert_array_equal(out, _numpy_order(tab, nzb[:n], nzw[:n], point))
        np.testing.assert_array_equal(nout, _numpy_order(parts, nzb[:n], nzw[:n], normal))
    vertices = 50
    pos = rng.normal(size=(vertices, 3)).astype(dtype)
    nrm = rng.normal(size=(vertices, 3)).astype(dtype)
    b = rng.integers(0, bones, size=(vertices, 4)).astype(np.int64)
    w = rng.dirichlet(np.ones(4), size=vertices).astype(dtype)
    w[::3, 2:] = 0  # some vertices of fewer influences
    got = []
    for shared in (True, False):
        p, q = np.empty((times, vertices, 3), dtype), np.empty((times, vertices, 3), dtype)
        linear_kernel(pos, nrm, b, w, tab, parts, p, q, dtype(1e-30), shared)
        got.append((p, q))
    np.testing.assert_array_equal(got[0][0], got[1][0])
    np.testing.assert_array_equal(got[0][1], got[1][1])
    assert np.allclose(np.linalg.norm(got[0][1], axis=-1), 1, atol=1e-5)
