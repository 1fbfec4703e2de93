"""The compiled skinners (bonevat.decode.compiled, numba) compute what the specification's do.

lbs and matrix: the kernel blends each vertex's per-bone [A | c] (formed in the texels' dtype as
the specification's affine_components forms them) left to right, then applies the blend once:
M = Σ_k w_k [A_k | c_k], v' = M (v, 1). The linear skinners evaluate the same expression in another
order, and the bound derived for them holds here by the same argument (tests/test_fastdecode.py's
docstring): every intermediate of influence k is bounded by S_k = ‖A_k‖ (‖v‖ + ‖p_k‖) + ‖p_k‖ +
‖D(p_k) − p_k‖ (a blended entry by Σ_k w_k of its bounds), each result rounds at most ~20 times in
sequence (4 products and sums per blended entry, 3 products and 3 sums to apply it, the affine
translation's 3 products and 3 sums), so the kernel and the specification, each within 20 eps
Σ_k w_k S_k of the exact value, differ by less than 64 eps Σ_k w_k S_k. Normals: the blended
rotations applied to a unit n are off by at most 64 eps Σ_k w_k ‖R_k‖, and normalising (here by
one reciprocal and three products: one rounding more than the specification's division) divides
that by the blend's length, so 2 · 64 eps Σ_k w_k ‖R_k‖ / length bounds the normals' difference.

dqs: the kernel performs the specification's operations in its order and dtype (the sign's dot
product x x0 + y y0 + z z0 + w w0 left to right, as np.sum over 4 components adds them; the blend
left to right over the influences; 1 / √|r|² times each part; v + r_w t + r⃗ × t with t = 2 r⃗ × v;
2 (r_w d⃗ − d_w r⃗ + r⃗ × d⃗)), with no fused multiply-add (bonevat.jit compiles without fastmath), so
its result is the specification's bit for bit and the comparison is exact. Fewer than four influences
are filled to four with the first influence's bone at weight zero: each adds ±0 to a blend summed
from +0, which leaves its bits (for finite texels).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_fastdecode import _rig, _scale, _unnormalised_normals

from bonevat import decode
from bonevat.decode import SPEC_SKINNERS
from bonevat.decode.compiled import COMPILED_SKINNERS


@pytest.mark.parametrize("mode", ["lbs", "matrix"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("lead", [(), (19,), (2, 5), (0,)])
@pytest.mark.parametrize("influences", [4, 1])
def test_compiled_linear_modes_equal_the_specification_within_the_rounding_bound(
    mode, dtype, lead, influences
):
    pos, nrm, b, w, texels, pivots = _rig(mode, dtype, lead, influences=influences)
    eps = float(np.finfo(dtype).eps)
    scale, rot = _scale(mode, pos, b, w, texels, pivots)
    for normals in (nrm, None):
        want = SPEC_SKINNERS[mode](pos, normals, b, w, texels, pivots)
        got = COMPILED_SKINNERS[mode](pos, normals, b, w, texels, pivots)
        assert got[0].dtype == want[0].dtype and got[0].shape == want[0].shape == (*lead, len(pos), 3)
        err = np.abs(got[0].astype(np.float64) - want[0]).max(axis=-1)
        assert np.all(err <= 64 * eps * scale)
        if normals is None:
            assert got[1] is None and want[1] is None
            continue
        assert got[1].shape == want[1].shape and got[1].dtype == want[1].dtype
        length = np.linalg.norm(_unnormalised_normals(mode, normals, b, w, texels), axis=-1)
        nerr = np.abs(got[1].astype(np.float64) - want[1]).max(axis=-1)
        assert np.all(nerr <= 2 * 64 * eps * rot / np.maximum(length, 1e-30))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("lead", [(), (19,), (2, 5), (0,), (150,)])
@pytest.mark.parametrize("influences", [4, 2, 1, 6])
def test_compiled_dqs_equals_the_specification_bit_for_bit(dtype, lead, influences):
    """Every path of the dqs skinner: up to four influences (fewer filled with the first's bone at
    weight zero) in tiles of 64 frames, 150 frames being two whole tiles and a part, the signs from
    the table of bone pairs; more than four influences in the kernel for any count."""
    pos, nrm, b, w, texels, pivots = _rig("dqs", dtype, lead, influences=influences)
    texels[..., ::3, :, :] *= -1.0  # some influences antipodal to the first: the sign fix acts
    for normals in (nrm, None):
        want = SPEC_SKINNERS["dqs"](pos, normals, b, w, texels, pivots)
        got = COMPILED_SKINNERS["dqs"](pos, normals, b, w, texels, pivots)
        assert got[0].dtype == want[0].dtype and got[0].shape == want[0].shape == (*lead, len(pos), 3)
        assert np.array_equal(got[0], want[0])
        assert (got[1] is None and want[1] is None) or np.array_equal(got[1], want[1])


@pytest.mark.parametrize("influences", [4, 3])
def test_compiled_dqs_of_a_rig_past_the_pair_table_equals_the_specification_bit_for_bit(influences):
    """A rig of more bones than the kernel indexes pairs of (bonevat.decode.compiled._PAIR_BONES):
    each vertex computes its own antipodality signs, the same bits."""
    from bonevat.decode.compiled import _PAIR_BONES

    pos, nrm, b, w, texels, pivots = _rig(
        "dqs", np.float32, (70,), vertices=300, bones=_PAIR_BONES + 9, influences=influences
    )
    texels[..., ::3, :, :] *= -1.0
    for normals in (nrm, None):
        want = SPEC_SKINNERS["dqs"](pos, normals, b, w, texels, pivots)
        got = COMPILED_SKINNERS["dqs"](pos, normals, b, w, texels, pivots)
        assert np.array_equal(got[0], want[0])
        assert (got[1] is None and want[1] is None) or np.array_equal(got[1], want[1])


def test_compiled_bound_has_teeth():
    """One bone's translation moved by 1000× the bound's scale in float32 is caught, and a dqs
    texel moved by one float32 step is seen by the exact comparison."""
    pos, _nrm, b, w, texels, pivots = _rig("lbs", np.float32, (3,))
    eps = float(np.finfo(np.float32).eps)
    scale, _ = _scale("lbs", pos, b, w, texels, pivots)
    moved = texels.copy()
    moved[..., 5, 0, 0] += np.float32(1000 * 64 * eps * scale.max())
    want, _ = SPEC_SKINNERS["lbs"](pos, None, b, w, texels, pivots)
    got, _ = COMPILED_SKINNERS["lbs"](pos, None, b, w, moved, pivots)
    assert not np.all(np.abs(got.astype(np.float64) - want).max(axis=-1) <= 64 * eps * scale)
    pos, _nrm, b, w, texels, pivots = _rig("dqs", np.float32, (3,))
    want, _ = SPEC_SKINNERS["dqs"](pos, None, b, w, texels, pivots)
    texels[1, 5, 1, 0] = np.nextafter(texels[1, 5, 1, 0], np.float32(np.inf))
    got, _ = COMPILED_SKINNERS["dqs"](pos, None, b, w, texels, pivots)
    assert not np.array_equal(got, want)


def test_compiled_skinners_refuse_out_of_range_bones_and_allow_slots_past_the_pivots():
    """Bone indices are checked before the kernels run (they do not check them); a texture's slots
    past the rig's bones (root motion) are never read."""
    for mode in ("lbs", "matrix", "dqs"):
        pos, nrm, b, w, texels, pivots = _rig(mode, np.float32, (4,))
        bad = b.copy()
        bad[7, 2] = texels.shape[-3]
        with pytest.raises(IndexError):
            COMPILED_SKINNERS[mode](pos, nrm, bad, w, texels, pivots)
        bad[7, 2] = -1
        with pytest.raises(IndexError):
            COMPILED_SKINNERS[mode](pos, nrm, bad, w, texels, pivots)
        b %= 20
        want = SPEC_SKINNERS[mode](pos, nrm, b, w, texels, pivots[:20])
        got = COMPILED_SKINNERS[mode](pos, nrm, b, w, texels, pivots[:20])
        assert np.abs(got[0] - want[0]).max() < 1e-4


def test_the_default_implementation_is_chosen_by_name():
    """SKINNERS (what evaluate, verify and the accuracy pass call) is the compiled one, chosen by
    name in bonevat.decode; every implementation is reachable by its name and none is writable."""
    assert decode.DEFAULT_IMPLEMENTATION == "compiled" and decode.SKINNERS is COMPILED_SKINNERS
    assert decode.skinners("spec") is SPEC_SKINNERS and decode.skinners("linear") is decode.LINEAR_SKINNERS
    assert set(decode.IMPLEMENTATIONS) == {"spec", "gathers", "linear", "compiled"}
    for impl in decode.IMPLEMENTATIONS.values():
        assert set(impl) == {"lbs", "matrix", "dqs", "vertex"}
        with pytest.raises(TypeError):
            impl["lbs"] = None
    with pytest.raises(ValueError):
        decode.skinners("fastest")


@pytest.mark.parametrize("mode", ["lbs", "matrix"])
def test_normals_from_the_positions_blend_are_the_bits_of_their_own_table(mode):
    """Where the normals' matrices are the positions' 3×3 parts (every matrix bake; an lbs bake whose
    scales are all exactly 1, where A = 1 · R holds R's bits) the skinner blends them once, with the
    positions' rows: the same products and sums in the same order as a blend of their own table
    (linear_tables' rotations, blended apart with shared=False), so the same bits."""
    from bonevat.decode.compiled import blend_tables, linear_tables

    pos, nrm, b, w, texels, pivots = _rig(mode, np.float32, (7,))
    if mode == "lbs":
        texels[..., 0, 3] = 1  # unit scales
    got_pos, got_nrm = COMPILED_SKINNERS[mode](pos, nrm, b, w, texels, pivots)
    mats, nmats = linear_tables(mode, texels, pivots, True)
    assert np.array_equal(nmats, mats.reshape(len(mats), 3, 4, -1)[:, :, :3].reshape(nmats.shape))
    bones = b.astype(np.int64)
    want_pos, want_nrm = blend_tables(pos, nrm, bones, w, mats, nmats, shared=False)
    assert np.array_equal(got_pos, want_pos) and np.array_equal(got_nrm, want_nrm)


@pytest.mark.parametrize("mode", ["lbs", "matrix"])
@pytest.mark.parametrize("lead", [(150,), (5,)])
@pytest.mark.parametrize("influences", [4, 3, 1])
def test_tiled_linear_kernel_is_the_shared_blends_bits(mode, lead, influences):
    """Up to four influences, normals from the positions' blend (or none): the skinner reads a table
    tiled by 64 frames by rows (bonevat.decode.compiled._linear4_kernel), fewer influences filled to
    four at weight zero. It performs bonevat.kernels.linear's operations in their order (each entry's
    blend left to right, row · (p, 1), the normal's length as a select), but for its blends' start
    from the first product where that kernel starts from zero (0 + x is x but for x = −0: only an
    entry whose every product is a zero can differ, in its sign: a vertex whose weights are all zero,
    which one influence at weight zero here gives), and a zero weight adds an exact zero where that
    kernel skips the influence: the same values as linear_kernel (through blend_tables), and the
    same bits wherever a weight is nonzero; 150 frames being two whole tiles and a part, 3,001
    vertices 23 blocks of 128 and a part."""
    from bonevat.decode.compiled import blend_tables, linear_tables

    pos, nrm, b, w, texels, pivots = _rig(mode, np.float32, lead, influences=influences)
    if mode == "lbs":
        texels[..., 0, 3] = 1  # unit scales: the normals take the positions' blend
    w[::5, -1] = 0  # some zero weights, which linear_kernel skips
    mats, nmats = linear_tables(mode, texels, pivots, False)
    bones = b.astype(np.int64)
    for normals in (nrm, None):
        got_pos, got_nrm = COMPILED_SKINNERS[mode](pos, normals, b, w, texels, pivots)
        want_pos, want_nrm = blend_tables(pos, normals, bones, w, mats, nmats, shared=True)
        assert np.array_equal(got_pos, want_pos)
        assert (got_nrm is None and want_nrm is None) or np.array_equal(got_nrm, want_nrm)
        # bits, zeros' signs included, wherever a weight is nonzero
        some = np.any(w != 0, axis=1)
        assert np.array_equal(got_pos[..., some, :].view(np.uint32), want_pos[..., some, :].view(np.uint32))
        assert got_nrm is None or np.array_equal(
            got_nrm[..., some, :].view(np.uint32), want_nrm[..., some, :].view(np.uint32)
        )
