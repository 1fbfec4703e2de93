"""The fast skinners compute what the specification's do: the gathers bit for bit, the linear
skinners (bonevat.decode.linear) within a derived float rounding bound.

bonevat.decode.spec's skin_lbs, skin_matrix and skin_dqs are the executable specification;
skin_*_fast (bonevat.decode.gathers) rearrange the same float operations in memory only:
gathers per component, vertex blocks, frames FAST_FRAMES at a time. Same operations in the same
order on the same dtype give the same bits, so the comparisons are exact (np.array_equal), with no
tolerance, in float32 (the GPU's arithmetic) and float64 (verify's encoding-only states).

float64 matrix is the specification's own skin_matrix (numpy's float64 einsum sums a row's three
products in another order than its float32 one): the same bits trivially.

The linear skinners (skin_lbs_linear, skin_matrix_linear) evaluate the same expression in another
order: every bone's [A | c] (A = s R(q / |q|) or the stored rows, c = p + (D(p) − p) − A p) once per
frame in the texels' dtype, then Σ_k w_k (A_k v + c_k) as a BLAS product. Both orders round every
intermediate of a vertex's influence k, each bounded by S_k = ‖A_k‖ (‖v‖ + ‖p_k‖) + ‖p_k‖ +
‖D(p_k) − p_k‖ (rows of A have norm ≤ ‖A‖; R's are unit), at most ~20 times in sequence, so they
differ by at most 2 · 20 · eps · Σ_k w_k S_k < 64 eps Σ_k w_k S_k (eps the dtype's). Normals:
Σ_k w_k R_k n (unit n) is off by at most 64 eps Σ_k w_k ‖R_k‖ before normalising, and
normalising divides that by the blend's length. These bounds are far below the GPU parity budget
(1e-5 of the diagonal, tests/test_shaders*.py), which the linear skinners meet unchanged.

skin_dqs_linear takes the specification's antipodality signs bit for
bit (the same dot product r_k · r_first, in the same order and dtype, per frame of each (first
bone, bone) pair) and blends Σ_k s_k w_k (r_k, d_k) in a BLAS product, then applies the blend
through 2 / |r|² instead of normalising first. The bound (_dqs_bound): each blended component is
a sum of K products, off by at most γ_K Σ_k w_k |q_k,c| < K eps A_c from the exact blend in either
order (A = Σ_k w_k |q_k| componentwise), so the two blends differ by ρ ≤ 2 K eps |A_r| in the real
part and δ ≤ 2 K eps |A_d| in the dual. Carried exactly through the rigid motion, with n = |r|
the exact blend's real norm and ρ ≤ n / 2: r / |r| moves by at most 2ρ / n, d / |r| by at most
2 (δ + |d̂| ρ) / n (d̂ = |d| / n), a unit quaternion's rotation of v by 2 |v| per unit of it, the
translation 2 vec(d̂ r̂*) by 2 (|Δd̂| + |d̂| |Δr̂| + |Δd̂| |Δr̂|): together at most
(4ρ (|v| + 3 |d̂|) + 8δ) / n, and 4ρ |n| / n for a normal n. Each evaluation of the motion then
rounds at most ~20 times in sequence quantities bounded by 5 |v| + 6 |d̂| (|n| · 5 for normals),
hence a further 2 · 20 · eps of that between the two.
"""

from __future__ import annotations

import numpy as np
import pytest

from bonevat import decode
from bonevat.decode import FAST_SKINNERS, LINEAR_SKINNERS, SPEC_SKINNERS, linear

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


def test_linear_skinners_by_mode():
    assert LINEAR_SKINNERS["lbs"] is decode.skin_lbs_linear and SPEC_SKINNERS["lbs"] is decode.skin_lbs
    assert LINEAR_SKINNERS["matrix"] is decode.skin_matrix_linear
    assert LINEAR_SKINNERS["dqs"] is decode.skin_dqs_linear


def _scale(mode, pos, b, w, texels, pivots):
    """(..., V) Σ_k w_k S_k of the module docstring, and (..., V) Σ_k w_k ‖A_k‖ for normals."""
    t = texels.astype(np.float64)
    p = pivots.astype(np.float64)[b]  # (V, K, 3)
    if mode == "lbs":
        lin = np.abs(t[..., 0, 3])[..., b]  # |s|: R's rows are unit
        moved = np.linalg.norm(t[..., 0, :3], axis=-1)[..., b]
        rot = np.ones_like(lin)
    else:
        lin = np.linalg.norm(t[..., :3, :3], axis=(-2, -1))[..., b]  # Frobenius ≥ the rows' norms
        moved = np.linalg.norm(t[..., :3, 3], axis=-1)[..., b]
        rot = lin
    pn = np.linalg.norm(p, axis=-1)
    vn = np.linalg.norm(pos.astype(np.float64), axis=-1)[:, None]
    s = lin * (vn + pn) + pn + moved
    w64 = w.astype(np.float64)
    return np.sum(w64 * s, axis=-1), np.sum(w64 * rot, axis=-1)


@pytest.mark.parametrize("mode", ["lbs", "matrix"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("lead", [(), (19,), (2, 5), (0,)])
@pytest.mark.parametrize("influences", [4, 1])
def test_linear_skinners_equal_the_specification_within_the_rounding_bound(
    mode, dtype, lead, influences, monkeypatch
):
    monkeypatch.setattr(linear, "LINEAR_DENSITY_LIMIT", np.inf)  # the products, whatever the rig
    pos, nrm, b, w, texels, pivots = _rig(mode, dtype, lead, influences=influences)
    eps = float(np.finfo(dtype).eps)
    scale, rot = _scale(mode, pos, b, w, texels, pivots)
    for normals in (nrm, None):
        want = SPEC_SKINNERS[mode](pos, normals, b, w, texels, pivots)
        got = LINEAR_SKINNERS[mode](pos, normals, b, w, texels, pivots)
        assert got[0].dtype == want[0].dtype and got[0].shape == want[0].shape == (*lead, len(pos), 3)
        err = np.abs(got[0].astype(np.float64) - want[0]).max(axis=-1)
        assert np.all(err <= 64 * eps * scale)
        if normals is None:
            assert got[1] is None and want[1] is None
            continue
        assert got[1].shape == want[1].shape
        # the blend's length before normalising
        length = np.linalg.norm(_unnormalised_normals(mode, normals, b, w, texels), axis=-1)
        nerr = np.abs(got[1].astype(np.float64) - want[1]).max(axis=-1)
        assert np.all(nerr <= 2 * 64 * eps * rot / np.maximum(length, 1e-30))


def _unnormalised_normals(mode, normals, b, w, texels):
    """Σ_k w_k R_k n (lbs: the unit rotation; matrix: A) in float64."""
    t = texels.astype(np.float64)
    if mode == "lbs":
        from bonevat.decode import rotation_components

        lin = np.moveaxis(rotation_components(np.moveaxis(t[..., 1, :], -1, 0)), (0, 1), (-2, -1))
    else:
        lin = t[..., :3, :3]
    m = np.sum(w.astype(np.float64)[:, :, None, None] * lin[..., b, :, :], axis=-3)
    return np.einsum("...ij,...j->...i", m, normals.astype(np.float64))


@pytest.mark.parametrize("mode", ["lbs", "dqs"])
def test_rigs_whose_vertices_share_few_bones_go_to_the_gathers(mode):
    """Influences drawn at random from 23 bones: the blocks' products would cost more than the
    gathers, so the linear skinners hand the call to them (bit for bit the specification's numbers)."""
    pos, nrm, b, w, texels, pivots = _rig(mode, np.float32, (3,))
    want = SPEC_SKINNERS[mode](pos, nrm, b, w, texels, pivots)
    got = LINEAR_SKINNERS[mode](pos, nrm, b, w, texels, pivots)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_linear_skinners_bound_has_teeth(monkeypatch):
    """One bone's translation moved by 1000× the bound's scale in float32 is caught."""
    monkeypatch.setattr(linear, "LINEAR_DENSITY_LIMIT", np.inf)
    pos, _nrm, b, w, texels, pivots = _rig("lbs", np.float32, (3,))
    eps = float(np.finfo(np.float32).eps)
    scale, _ = _scale("lbs", pos, b, w, texels, pivots)
    moved = texels.copy()
    moved[..., 5, 0, 0] += np.float32(1000 * 64 * eps * scale.max())
    want, _ = SPEC_SKINNERS["lbs"](pos, None, b, w, texels, pivots)
    got, _ = LINEAR_SKINNERS["lbs"](pos, None, b, w, moved, pivots)
    err = np.abs(got.astype(np.float64) - want).max(axis=-1)
    assert not np.all(err <= 64 * eps * scale)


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


# --- linear dqs ---


def _dqs_bound(pos, nrm, b, w, texels):
    """(..., V) bounds on |skin_dqs_linear − skin_dqs| for positions and normals (module docstring)."""
    eps = float(np.finfo(texels.dtype).eps)
    real = texels[..., 0, :][..., b, :]
    sign = np.where(np.sum(real * real[..., :1, :], axis=-1) < 0, -1.0, 1.0)  # the specification's
    t = texels.astype(np.float64)
    w64 = w.astype(np.float64)[..., None]
    r, d = t[..., 0, :][..., b, :], t[..., 1, :][..., b, :]
    n = np.linalg.norm(np.sum(w64 * sign[..., None] * r, axis=-2), axis=-1)
    dhat = np.linalg.norm(np.sum(w64 * sign[..., None] * d, axis=-2), axis=-1) / n
    rho = 2 * b.shape[1] * eps * np.linalg.norm(np.sum(w64 * np.abs(r), axis=-2), axis=-1)
    delta = 2 * b.shape[1] * eps * np.linalg.norm(np.sum(w64 * np.abs(d), axis=-2), axis=-1)
    assert np.all(rho <= n / 2)  # the bound's premise: no blend within rounding of a zero real part
    v = np.linalg.norm(pos.astype(np.float64), axis=-1)
    nn = np.linalg.norm(nrm.astype(np.float64), axis=-1)
    pos_bound = (4 * rho * (v + 3 * dhat) + 8 * delta) / n + 2 * 20 * eps * (5 * v + 6 * dhat)
    return pos_bound, 4 * rho * nn / n + 2 * 20 * eps * 5 * nn


def _assert_dqs_within_bound(pos, nrm, b, w, texels):
    want = SPEC_SKINNERS["dqs"](pos, nrm, b, w, texels)
    got = decode.skin_dqs_linear(pos, nrm, b, w, texels)
    assert got[0].dtype == want[0].dtype and got[0].shape == want[0].shape
    pb, nb = _dqs_bound(pos, nrm, b, w, texels)
    assert np.all(np.abs(got[0].astype(np.float64) - want[0]).max(axis=-1) <= pb)
    assert np.all(np.abs(got[1].astype(np.float64) - want[1]).max(axis=-1) <= nb)
    return got, want


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("lead", [(), (19,), (2, 5), (0,)])
@pytest.mark.parametrize("influences", [4, 1])
def test_linear_dqs_equals_the_specification_within_the_rounding_bound(dtype, lead, influences, monkeypatch):
    monkeypatch.setattr(linear, "LINEAR_DENSITY_LIMIT", np.inf)  # the products, whatever the rig
    pos, nrm, b, w, texels, _ = _rig("dqs", dtype, lead, influences=influences)
    if not np.prod(lead):
        got = decode.skin_dqs_linear(pos, nrm, b, w, texels)
        assert got[0].shape == got[1].shape == (*lead, len(pos), 3)
        return
    got, _ = _assert_dqs_within_bound(pos, nrm, b, w, texels)
    assert got[0].shape == (*lead, len(pos), 3)
    assert decode.skin_dqs_linear(pos, None, b, w, texels)[1] is None


def _sign_rig():
    """Bones 0..3 over 6 frames, vertices whose sign reference (influence 0) decides their blend."""
    f = 6
    tx = np.zeros((f, 4, 2, 4), np.float32)
    tx[:, :, 0, 3] = 1.0  # identities
    tx[:, :, 1, :3] = np.arange(12, dtype=np.float32).reshape(4, 3) * 0.1  # dual parts: translations
    theta = np.linspace(0.0, np.pi, f)  # bone 1 turns through the orthogonal of bone 0 mid-clip
    tx[:, 1, 0, :] = np.stack([np.sin(theta), 0 * theta, 0 * theta, np.cos(theta)], axis=1)
    tx[2, 1, 0, :] = (1.0, 0.0, 0.0, 0.0)  # r_1 · r_0 = 0 exactly: no flip (the fix flips below 0)
    tx[3, 1, 0, :] = (1.0, 0.0, 0.0, -1e-30)  # a dot just below 0: flipped
    tx[:, 2, 0, :] = (0.6, 0.0, 0.0, -0.8)  # r_2 · r_0 = −0.8: always flipped
    tx[:, 3, 0, :] = (0.6, 0.8, 0.0, 0.0)  # r_3 · r_0 = 0, r_3 · r_2 = 0.36
    tx[4, 3, 0, :] = (1e4, 1.0, -1e4, -0.75)  # with r_0 below: only the left-to-right sum gives < 0
    tx[4, 0, 0, :] = (1e4, 1.0, 1e4, 1.0)
    tx[:, :2] *= np.where(np.arange(f) % 2, -1.0, 1.0).astype(np.float32)[:, None, None, None]  # antipodes
    bones = np.array([[0, 1, 2, 3], [0, 2, 3, 1], [1, 0, 3, 2], [0, 3, 2, 1], [2, 3, 0, 1], [0, 1, 0, 1]])
    weights = np.array(
        [
            [0.25, 0.25, 0.25, 0.25],
            [0.0, 0.5, 0.5, 0.0],  # the reference bone weighs nothing: it still decides the signs
            [0.1, 0.2, 0.3, 0.4],
            [0.0, 0.0, 0.5, 0.5],
            [0.7, 0.3, 0.0, 0.0],
            [0.5, 0.5, 0.0, 0.0],
        ],
        np.float32,
    )
    rng = np.random.default_rng(5)
    pos = rng.normal(size=(len(bones), 3)).astype(np.float32)
    return pos, pos / np.linalg.norm(pos, axis=1, keepdims=True), bones, weights, tx


def test_linear_dqs_takes_the_specifications_signs():
    """Antipodal dual quaternions (every other frame negated), a bone crossing the orthogonal of the
    reference mid-clip (a dot of exactly 0 keeps the sign, one just below 0 flips it), a zero-weight
    reference, and a dot whose sign only the specification's left-to-right sum gives: the linear
    skinner follows every decision. A different decision moves the vertex by far more than the
    bound: the same rig with the alternative reference (the strongest influence) does."""
    pos, nrm, b, w, tx = _sign_rig()
    r3, r0 = tx[4, 3, 0], tx[4, 0, 0]
    assert np.sum(r3 * r0) < 0 and float(np.sum(r3.astype(np.float64) * r0)) > 0
    _, want = _assert_dqs_within_bound(pos, nrm, b, w, tx)
    strongest = np.argsort(-w, axis=1, kind="stable")  # the strongest influence first
    rb, rw = np.take_along_axis(b, strongest, 1), np.take_along_axis(w, strongest, 1)
    other, _ = SPEC_SKINNERS["dqs"](pos, nrm, rb, rw, tx)
    pb, _ = _dqs_bound(pos, nrm, b, w, tx)
    assert np.any(np.abs(other.astype(np.float64) - want[0]).max(axis=-1) > 100 * pb)


def test_linear_dqs_bound_has_teeth(monkeypatch):
    """One bone's dual part moved by 1000× the bound's largest value is caught."""
    monkeypatch.setattr(linear, "LINEAR_DENSITY_LIMIT", np.inf)
    pos, nrm, b, w, texels, _ = _rig("dqs", np.float32, (3,))
    pb, _ = _dqs_bound(pos, nrm, b, w, texels)
    moved = texels.copy()
    moved[:, 5, 1, 0] += np.float32(1000 * pb.max())
    want, _ = SPEC_SKINNERS["dqs"](pos, None, b, w, texels)
    got, _ = decode.skin_dqs_linear(pos, None, b, w, moved)
    assert not np.all(np.abs(got.astype(np.float64) - want).max(axis=-1) <= pb)


def test_linear_dqs_blocks_share_a_first_bone():
    """Every block's vertices have one first bone, its columns' pairs name it: its signs are one
    per bone and frame."""
    pos, nrm, b, w, _, _ = _rig("dqs", np.float32, ())
    plan = decode.dqs_blocks(pos, nrm, b, w, np.float32, rows=100)
    seen = np.zeros(len(pos), int)
    for start, count, c0, u, x in plan.blocks:
        rows = plan.perm[start : start + count]
        seen[rows] += 1
        assert count <= 100 and len(set(b[rows, 0])) == 1
        assert np.all(plan.pair_ref[c0 : c0 + u] == b[rows[0], 0])
        assert np.allclose(x.sum(axis=0), 1.0, atol=1e-6)  # each vertex's weights, all in its columns
    assert np.all(seen == 1)
