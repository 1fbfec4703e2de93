"""The compiled float16 rounding (bonevat.kernels.halfs) against its numpy specification
(:func:`bonevat.encode.halfs.to_half` with the kernels off): the same 16 bits for every value.

Bit-exact, so no tolerance: both round the float64 to nearest with ties to even and snap values
below 2**-14 the same way. The values are those where a rounding could differ: every float16's
neighbourhood (the value itself, the midpoints to its neighbours and one float64 ulp either side of
them), the subnormal range and its 2**-15 tie, ±0, the overflow edge (65504, 65520 and their
neighbours), infinities, and random magnitudes over the float64 exponents a texture holds.
"""

from __future__ import annotations

import numpy as np
import pytest

from bonevat import jit
from bonevat.encode.halfs import to_half
from bonevat.kernels.halfs import to_half_bits


@pytest.fixture(autouse=True)
def _unforced(monkeypatch):
    monkeypatch.delenv("BONEVAT_KERNELS", raising=False)  # each test picks its path itself


def _spec(values: np.ndarray) -> np.ndarray:
    with jit.kernels_for(0):  # the numpy path whatever the size
        return to_half(values)


def _edges() -> np.ndarray:
    finite = np.arange(0x7C00, dtype=np.uint16).view(np.float16).astype(np.float64)  # every positive half
    mids = (finite[:-1] + finite[1:]) / 2  # exact in float64: ties of the rounding
    near = np.concatenate([mids, np.nextafter(mids, 0.0), np.nextafter(mids, np.inf)])
    special = np.array([0.0, 2.0**-15, 2.0**-14, 65504.0, 65519.99999999999, 65520.0, 1e300, np.inf])
    special = np.concatenate([special, np.nextafter(special, 0.0), np.nextafter(special, np.inf)])
    tiny = np.linspace(0.0, 2.0**-13, 4097)
    out = np.concatenate([finite, near, special, tiny])
    return np.concatenate([out, -out])


def test_the_kernel_rounds_every_edge_as_the_numpy_path():
    values = _edges()
    with np.errstate(over="ignore"):
        expected = _spec(values)
    got = to_half_bits(values)
    assert got.dtype == np.float16 and got.shape == values.shape
    np.testing.assert_array_equal(got.view(np.uint16), expected.view(np.uint16))


def test_the_kernel_rounds_random_texels_as_the_numpy_path():
    rng = np.random.default_rng(7)
    values = rng.standard_normal((300, 257, 4)) * 10.0 ** rng.integers(-12, 7, (300, 257, 4))
    with np.errstate(over="ignore"):
        expected = _spec(values)
    got = to_half_bits(values)
    assert got.shape == values.shape
    np.testing.assert_array_equal(got.view(np.uint16), expected.view(np.uint16))


@pytest.mark.parametrize("kernels", [True, False])
def test_a_nan_is_left_to_the_numpy_path(kernels):
    values = np.array([1.0, np.nan, 2.0**-20, 3.0])
    assert to_half_bits(values) is None
    with jit.kernels_for(10**9 if kernels else 0):
        got = to_half(values)
    np.testing.assert_array_equal(got.view(np.uint16), _spec(values).view(np.uint16))


def test_to_half_takes_the_kernel_for_a_large_image(monkeypatch):
    calls = []
    import bonevat.kernels.halfs as halfs

    real = halfs.to_half_bits
    monkeypatch.setattr(halfs, "to_half_bits", lambda v: calls.append(v.size) or real(v))
    values = np.linspace(-3.0, 3.0, 4096).reshape(64, 16, 4)
    with jit.kernels_for(10**9):
        got = to_half(values)
    assert calls == [values.size]
    np.testing.assert_array_equal(got.view(np.uint16), _spec(values).view(np.uint16))
