"""The compiled rounding of a float64 texture to float16 with no subnormals.

:func:`to_half_bits` computes what :func:`bonevat.encode.halfs.to_half` computes (its numpy path is
the specification, tests/test_half_kernel.py compares their bits), in one pass over the values instead
of numpy's float64 → float16 cast (a scalar loop in numpy, about 50 ns a value) and its masks.

The rounding is done on the float64's bits: a value of magnitude at least 2**-14 keeps its sign,
its exponent rebiased from 1023 to 15 and the top 10 of its 52 mantissa bits, rounded to nearest
with ties to even on the 42 bits dropped (a carry out of the mantissa raises the exponent, up to
infinity's 0x7c00); exponents past float16's give infinity. Below 2**-14 the value is rounded to
the nearer of 0 and ±2**-14 (ties to ±2**-14), 0 being +0 whatever the sign, as the numpy path's
``np.where`` writes it. NaN has no single float16 the numpy cast is documented to give, so a
texture holding one is left to the numpy path.
"""

from __future__ import annotations

import numpy as np

from bonevat.jit import kernel


@kernel
def _half_bits(values, raw, out):  # pragma: no cover - compiled
    """out[i] the float16 bits of values[i] (float64; raw its bits as int64) as described in the
    module's head; returns False (out unfinished) at the first NaN."""
    for i in range(values.shape[0]):
        v = values[i]
        a = abs(v)
        if a < 6.103515625e-05:  # 2**-14, the smallest normal float16
            if a >= 3.0517578125e-05:  # 2**-15: the nearer of 0 and 2**-14 is 2**-14 (ties too)
                out[i] = np.uint16(0x8400 if v < 0.0 else 0x0400)
            else:
                out[i] = np.uint16(0)
            continue
        bits = raw[i]
        sign = np.int64(0x8000) if bits < 0 else np.int64(0)
        exponent = ((bits >> 52) & 0x7FF) - 1023 + 15
        if exponent >= 31:
            if exponent == 0x7FF - 1023 + 15 and (bits & 0xFFFFFFFFFFFFF) != 0:
                return False
            out[i] = np.uint16(sign | 0x7C00)
            continue
        mantissa = bits & 0xFFFFFFFFFFFFF
        kept = mantissa >> 42
        dropped = mantissa & 0x3FFFFFFFFFF
        half = (exponent << 10) + kept
        if dropped > 0x20000000000 or (dropped == 0x20000000000 and (kept & 1) == 1):
            half += 1
        out[i] = np.uint16(sign | half)
    return True


def to_half_bits(values: np.ndarray) -> np.ndarray | None:
    """float64 ``values`` → float16 of the same shape, as :func:`bonevat.encode.halfs.to_half`; None
    when a value is NaN."""
    flat = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    out = np.empty(flat.shape, np.uint16)
    if not _half_bits(flat, flat.view(np.int64), out):
        return None
    return out.view(np.float16).reshape(np.shape(values))
