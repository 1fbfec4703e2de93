"""The fast skinners compute what the specification's do, bit for bit.

decode.py's skin_lbs, skin_matrix and skin_dqs are the executable specification; skin_*_fast (what
SKINNERS, hence evaluate and verify, call) rearrange the same float operations in memory only:
gathers per component, vertex blocks, frames FAST_FRAMES at a time. Same operations in the same
order on the same dtype give the same bits, so the comparisons are exact (np.array_equal), with no
tolerance, in float32 (the GPU's arithmetic) and float64 (verify's encoding-only states).

float64 matrix is the specification's own skin_matrix (numpy's float64 einsum sums a row's three
products in another order than its float32 one): the same bits trivially.
"""

from __future__ import annotations

import numpy as np
import pytest

from bonevat import decode
from bonevat.decode import FAST_SKINNERS, SKINNERS, SPEC_SKINNERS

TEXELS = {"lbs": 2, "matrix": 3, "dqs": 2}


def _rig(mode, dtype, lead, vertices=3001, bones=23, influences=4, seed=0):
    """Random inputs of the skinners' shapes: V not a multiple of any block, frames past FAST_FRAMES."""
    rng = np.random.default_rng(seed)
    texels = rng.normal(size=(*lead, bones, TEXELS[mode], 4)).astype(dtype)
    pos = rng.normal(size=(vertices, 3)).astype(dtype)
    nrm = (pos / np.linalg.norm(pos, axis=1, keepdims=True)).astype(dtype)
    b = rng.integers(0, bones, size=(vertices, influences))
    w = rng.dirichlet(np.ones(influences), size=vertices).astype(np.float32)
    pivots = rng.normal(size=(bones, 3)).astype(dtype)
    return pos, nrm, b, w, texels, pivots


@pytest.mark.parametrize("mode", ["lbs", "matrix", "dqs"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("lead", [(), (3,), (19,), (2, 5), (0,)])
@pytest.mark.parametrize("influences", [4, 2, 1])
def test_fast_skinners_equal_the_specification_bit_for_bit(mode, dtype, lead, influences):
    pos, nrm, b, w, texels, pivots = _rig(mode, dtype, lead, influences=influences)
    for normals in (nrm, None):
        want = SPEC_SKINNERS[mode](pos, normals, b, w, texels, pivots)
        got = FAST_SKINNERS[mode](pos, normals, b, w, texels, pivots)
        assert got[0].dtype == want[0].dtype and got[0].shape == want[0].shape == (*lead, len(pos), 3)
        assert np.array_equal(got[0], want[0])
        if normals is None:
            assert got[1] is None and want[1] is None
        else:
            assert got[1].shape == want[1].shape and np.array_equal(got[1], want[1])


def test_dqs_antipodal_influences_take_the_same_sign_fix():
    """Negated dual quaternions (the same rigid motion) on some influences: the fix flips them."""
    pos, nrm, b, w, texels, pivots = _rig("dqs", np.float32, (4,), seed=3)
    texels[:, ::2] *= -1.0
    want = SPEC_SKINNERS["dqs"](pos, nrm, b, w, texels, pivots)
    got = FAST_SKINNERS["dqs"](pos, nrm, b, w, texels, pivots)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_skinners_used_by_evaluate_and_verify_are_the_fast_ones():
    assert SKINNERS["lbs"] is decode.skin_lbs_fast and SPEC_SKINNERS["lbs"] is decode.skin_lbs
    assert SKINNERS["matrix"] is decode.skin_matrix_fast and SKINNERS["dqs"] is decode.skin_dqs_fast


def test_bit_for_bit_can_fail_on_another_summation_order():
    """The exact comparison has teeth: the same influences summed right to left (a legitimate
    reordering in real arithmetic) differ from the specification in float32."""
    pos, _nrm, b, w, texels, pivots = _rig("lbs", np.float32, (3,))
    want, _ = SPEC_SKINNERS["lbs"](pos, None, b, w, texels, pivots)
    reversed_, _ = SPEC_SKINNERS["lbs"](pos, None, b[:, ::-1], w[:, ::-1], texels, pivots)
    assert np.allclose(reversed_, want, rtol=0, atol=1e-5)
    assert not np.array_equal(reversed_, want)


def test_texture_slots_past_the_pivots_are_allowed():
    """A texture may hold more slots than the rig's bones (the root-motion slot): the pivots cover
    the bones only, and skinning never reads the extra slots."""
    for mode in ("lbs", "matrix", "dqs"):
        pos, nrm, b, w, texels, pivots = _rig(mode, np.float32, (9,))
        b %= 20  # the rig's bones 0..19 of the texture's 23 slots
        want = SPEC_SKINNERS[mode](pos, nrm, b, w, texels, pivots[:20])
        got = FAST_SKINNERS[mode](pos, nrm, b, w, texels, pivots[:20])
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_out_of_range_bones_are_refused():
    pos, nrm, b, w, texels, pivots = _rig("lbs", np.float32, ())
    b[7, 2] = texels.shape[-3]
    with pytest.raises(IndexError):
        FAST_SKINNERS["lbs"](pos, nrm, b, w, texels, pivots)
    with pytest.raises(IndexError):
        SPEC_SKINNERS["lbs"](pos, nrm, b, w, texels, pivots)
