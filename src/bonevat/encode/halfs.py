"""Half-float texels with no subnormals.

A bone texture is read by engines that do not all keep float16 subnormals (magnitudes below
2**-14). Godot's EXR loader is one: it reads every half channel as float32 and writes it back with
``Math::make_half_float`` (core/math/math_funcs.h; the same branch in every version read, from
Godot 3 to current 4.x master), whose branch for exponents at or below -15 stores zero
("denormals do not work for 3D"). A bake that held such a
texel would be skinned differently by that engine than by bonevat's own decoder.

So the encoder never writes one: every value whose magnitude is below the smallest normal half,
2**-14, is rounded to the nearer of 0 and ±2**-14 (ties to ±2**-14), and every other value is
rounded to float16 as usual. A loader that flushes subnormals then changes nothing, and a loader
that keeps them changes nothing either.

Cost, per texel component: where |v| < 2**-14 the stored value is within 2**-15 (≈ 3.05e-5) of v
instead of within 2**-25; elsewhere nothing changes. The precision stage measures the texture
after this rounding (:func:`bonevat.stages.precision.measure_candidates`), so the drift figures a
bake reports, and ``--precision auto``'s choice, include it. What it costs a vertex, per mode:

- translations (lbs D(p) − p, column 3 of a matrix row, vertex-mode positions): up to √3 · 2**-15
  scene units where all three components are tiny;
- a rotation's small components (the lbs and dqs real quaternion, normalised by the shader after
  blending; a matrix's linear part): the rotation changes by at most about 2·√3 · 2**-15 rad,
  which moves a vertex by that much times its distance from the pivot (at most the mesh's
  diagonal); normalisation only rescales the quaternion, and the lbs scale s is a separate channel
  (a subnormal s, a bone all but collapsed, moves a vertex by 2**-15 of its distance at most);
- the dqs dual part: its translation 2 · q_d · conj(q_r) moves by up to 2 · 2 · 2**-15 units.

Relative to the texture-drift budget (1e-3 of the diagonal) these are small for meshes of
everyday size; for a mesh a few centimetres across the bake's own measurement shows when half
no longer fits, and ``auto`` then bakes float32.
"""

from __future__ import annotations

import numpy as np

from bonevat.jit import use_kernels

#: The smallest positive normal float16: 2**-14.
HALF_MIN_NORMAL = float(np.finfo(np.float16).smallest_normal)


def to_half(values: np.ndarray) -> np.ndarray:
    """``values`` as float16 with every would-be subnormal rounded to the nearer of 0 and ±2**-14.

    A large array (:func:`bonevat.jit.use_kernels` of its size) is rounded by the compiled
    :func:`bonevat.kernels.halfs.to_half_bits`, the same bits in one pass; the code below is its
    specification."""
    if np.size(values) and use_kernels(np.size(values)):
        from bonevat.kernels.halfs import to_half_bits

        half = to_half_bits(values)
        if half is not None:
            return half
    v = np.asarray(values, np.float64)
    half = v.astype(np.float16)
    tiny = np.abs(v) < HALF_MIN_NORMAL
    if np.any(tiny):
        snapped = np.where(np.abs(v) >= 0.5 * HALF_MIN_NORMAL, np.sign(v) * HALF_MIN_NORMAL, 0.0)
        half[tiny] = snapped[tiny].astype(np.float16)
    return half


def subnormal_count(image: np.ndarray) -> int:
    """How many components of a float16 image are subnormal (non-zero, below 2**-14)."""
    a = np.abs(np.asarray(image, np.float64))
    return int(np.count_nonzero((a > 0) & (a < HALF_MIN_NORMAL)))
