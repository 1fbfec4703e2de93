"""The bake's accuracy pass for lbs and matrix is products of per-bone matrix differences.

clip_errors measures the linear modes by products of the vertices' weight ⊗ [v; 1] rows with
per-bone-frame 3×4 differences (accuracy.linear_clip_errors) instead of skinning every vertex at
every frame (accuracy.clip_errors_per_vertex, the path it replaced, still dqs's). They compute the
same quantities; the tolerances are what each one's arithmetic leaves:

* the linear products run in float32 on differences: each of the 16 terms of a vertex (4 bones ×
  [v; 1]) is rounded once on storage and once per product and sum, so a figure moves by at most
  ~40 float32 ulps of Σ |terms| ≤ 4 · max |ΔM| · (|v| + 1);
* the per-vertex path decodes the stored texels in float32 arithmetic (the GPU's), the linear one
  propagates the texels' rounding exactly: their drifts differ by that arithmetic, a few float32
  ulps (≤ 64 here) of the skinned coordinates.

dqs keeps the per-vertex pass, through SKINNERS' linear dqs skinner (per-bone dual quaternion
products, decode.skin_dqs_linear) and the exact blend as products (skin_matrices_linear): its
figures equal those of the specification's per-vertex skins (skin_dqs, skin_matrices) within the
skins' rounding bounds (tests/test_fastdecode.py), carried through the distances and maxima:
| max_f |a_f| − max_f |b_f| | ≤ max_f |a_f − b_f| ≤ √3 × the per-coordinate bound.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_fastdecode import _dqs_bound

from bonevat import accuracy
from bonevat.accuracy import VertexSet, clip_errors_per_vertex, linear_clip_errors, lod_inputs, vertex_blocks
from bonevat.anim.transforms import compose_trs
from bonevat.decode import bone_affines, linear, skin_dqs, skin_lbs, skin_matrices, skin_matrix
from bonevat.encode.bones import encode_dqs, encode_lbs, encode_matrix

EPS32 = float(np.finfo(np.float32).eps)
ENCODERS = {"lbs": encode_lbs, "matrix": encode_matrix, "dqs": encode_dqs}


def _rig(mode, frames=13, bones=21, vertices=700, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(frames, bones, 4))
    scale = 1.0 + 0.2 * rng.random((frames, bones, 3))  # non-uniform: lbs has a real fit error
    deltas = compose_trs(rng.normal(size=(frames, bones, 3)), q, scale)
    pivots = rng.normal(size=(bones, 3))
    texels, _ = ENCODERS[mode](deltas, pivots)
    pos = rng.normal(size=(vertices, 3))
    b = np.stack([rng.permutation(bones)[:4] for _ in range(vertices)])
    w = -np.sort(-np.round(rng.dirichlet(np.ones(4), size=vertices) * 255) / 255, axis=1)  # strongest first
    w[:, 3] = 1.0 - w[:, :3].sum(axis=1)
    w[::7, 2:] = 0.0  # some vertices with fewer influences (the LODs skip them)
    w[::7, 1] = 1.0 - w[::7, 0]
    mesh = (np.arange(vertices) >= vertices // 3).astype(np.int64)
    vs = VertexSet(pos, b, w, mesh)
    stored = {
        "half": (texels.astype(np.float16), pivots.astype(np.float16)),
        "float": (texels.astype(np.float32), pivots.astype(np.float32)),
    }
    offsets = np.array([0, vertices // 3, vertices])
    return vs, deltas, texels, pivots, stored, offsets


@pytest.mark.parametrize("mode", ["lbs", "matrix"])
def test_bone_affines_are_what_the_skinner_applies(mode):
    vs, _, texels, pivots, _, _ = _rig(mode)
    want, _ = {"lbs": skin_lbs, "matrix": skin_matrix}[mode](
        vs.positions, None, vs.bones, vs.weights, texels, pivots
    )
    m = bone_affines(mode, texels, pivots)
    hom = np.concatenate([vs.positions, np.ones((len(vs.positions), 1))], axis=1)
    got = np.einsum("vk,fvkij,vj->fvi", vs.weights, m[:, vs.bones], hom)
    assert np.abs(got - want).max() <= 64 * np.finfo(np.float64).eps * np.abs(want).max()


@pytest.mark.parametrize("mode", ["lbs", "matrix"])
def test_linear_measurement_equals_the_per_vertex_one(mode):
    args = _rig(mode)
    vs, deltas, texels, pivots, stored, _offsets = args
    new = linear_clip_errors(*args, mode=mode)
    old = clip_errors_per_vertex(*args, mode=mode)
    hom = np.abs(vs.positions).max() * np.sqrt(3) + 1.0
    fitted = bone_affines(mode, texels, pivots)
    dfit = np.abs(fitted - deltas[..., :3, :]).max()
    coords = max(np.abs(e.bounds_max).max() for e in old.values())
    for p in stored:
        a, b = new[p], old[p]
        # the per-vertex path subtracts two float64 skins: its own rounding, a few ulps of coords
        noise64 = 64 * np.finfo(np.float64).eps * coords
        tol_fit = 40 * EPS32 * 4 * dfit * hom + noise64
        assert np.abs(a.fit - b.fit).max() <= tol_fit
        if mode == "lbs":  # non-uniform scale: translation + quaternion cannot hold it
            assert b.fit.max() > 100 * tol_fit
        assert np.abs(a.stored - b.stored).max() <= 64 * EPS32 * coords
        assert a.loop_gap == b.loop_gap
        for k in b.lod:
            dlod = np.abs(deltas[..., :3, :]).max()  # (X_k − X) multiplies D itself
            assert np.abs(a.lod[k] - b.lod[k]).max() <= 40 * EPS32 * 4 * (dfit + dlod) * hom + noise64
        assert np.all(np.abs(a.bounds_min - b.bounds_min) <= 64 * EPS32 * coords)
        assert np.all(np.abs(a.bounds_max - b.bounds_max) <= 64 * EPS32 * coords)
    # half moves vertices far more than float32 arithmetic: the comparison above has teeth
    assert new["half"].stored.max() > 20 * 64 * EPS32 * coords


def test_frame_chunks_change_no_figure_beyond_float32_rounding():
    """One frame per chunk against all at once: the same terms, summed by BLAS in products of
    another width (its float32 blocking may differ), so within the products' rounding."""
    args = _rig("lbs", frames=9)
    whole = linear_clip_errors(*args, mode="lbs")
    parts = linear_clip_errors(*args, mode="lbs", budget=1)
    for p in whole:
        for f in ("fit", "stored", "bounds_min", "bounds_max"):
            a, b = getattr(whole[p], f), getattr(parts[p], f)
            assert np.abs(a - b).max() <= 40 * EPS32 * 4 * np.abs(b).max(), (p, f)


def test_vertex_blocks_cover_every_vertex_once():
    vs = _rig("lbs")[0]
    blocks = vertex_blocks(vs.bones, vs.weights, cap=6, rows=50)
    rows = np.concatenate([r for r, _ in blocks])
    assert np.array_equal(np.sort(rows), np.arange(len(vs.bones)))
    for r, used in blocks:
        live = vs.bones[r][vs.weights[r] != 0]
        assert np.all(np.isin(live, used))


def test_dqs_measurement_equals_the_specifications_per_vertex_one(monkeypatch):
    monkeypatch.setattr(linear, "LINEAR_DENSITY_LIMIT", np.inf)  # the products, whatever the rig
    args = _rig("dqs")
    vs, deltas, texels, _pivots, stored, _offsets = args
    new = clip_errors_per_vertex(*args, mode="dqs")
    monkeypatch.setattr(accuracy, "SKINNERS", {"dqs": skin_dqs})
    per_vertex = lambda p, b, w, m: (skin_matrices(p, b, w, m), None)  # noqa: E731
    monkeypatch.setattr(accuracy, "skin_matrices_linear", per_vertex)
    old = clip_errors_per_vertex(*args, mode="dqs")
    eps64 = np.finfo(np.float64).eps
    # Σ w D v by products against per vertex: 64 eps Σ_k w_k ‖D_k‖ (|v| + 1), as tests/test_fastdecode.py
    dn = np.linalg.norm(deltas[..., :3, :], axis=(-2, -1))[:, vs.bones]  # (F, V, 4)
    vn = np.linalg.norm(vs.positions, axis=1) + 1.0
    exact = 64 * eps64 * np.sum(vs.weights * dn, axis=-1) * vn  # (F, V)

    def skin_bound(bones, weights, tx, rows=slice(None)):  # (V,) over the frames, √3 for distances
        pb, _ = _dqs_bound(vs.positions[rows], vs.positions[rows], bones, weights, tx)
        return np.sqrt(3) * pb

    fit_bound = (skin_bound(vs.bones, vs.weights, texels) + np.sqrt(3) * exact).max(axis=0)
    for p, (texels_p, _) in stored.items():
        a, b = new[p], old[p]
        assert np.all(np.abs(a.fit - b.fit) <= fit_bound)
        drift32 = skin_bound(vs.bones, vs.weights.astype(np.float32), texels_p.astype(np.float32))
        drift_bound = (drift32 + skin_bound(vs.bones, vs.weights, texels)).max(axis=0)
        assert np.all(np.abs(a.stored - b.stored) <= drift_bound)
        assert np.all(np.abs(a.bounds_min - b.bounds_min) <= drift32.max() / np.sqrt(3))
        assert np.all(np.abs(a.bounds_max - b.bounds_max) <= drift32.max() / np.sqrt(3))
        assert abs(a.loop_gap - b.loop_gap) <= 2 * np.sqrt(3) * exact.max()
        for k, (sel, bk, wk) in lod_inputs(vs, "dqs").items():
            lod_bound = (skin_bound(bk, wk, texels, sel) + np.sqrt(3) * exact[:, sel]).max(axis=0)
            assert np.all(np.abs(a.lod[k][sel] - b.lod[k][sel]) <= lod_bound)
    # the comparisons have teeth: the figures themselves are far above their bounds, and the float
    # bound does not hold between half's drift and float's (precisions mixed up would fail)
    assert np.all(old["float"].fit > 100 * fit_bound)
    assert not np.all(np.abs(new["half"].stored - old["float"].stored) <= drift_bound)
