"""The compiled skinners (bonevat.kernels.skin) against the numpy functions that specify them.

None of the numpy paths is bit-exact to a fixed order of operations (BLAS products sum in their own
order and may fuse multiply-adds), so each kernel is held to a bound derived from the float
operations of the two paths, stated per test: with u the unit roundoff, a sum of n products computed
in any order is within γ_n · S of the exact value, γ_n = n·u / (1 − n·u) and S the sum of the
products' magnitudes; two such evaluations of the same sum are within 2 γ_n S of each other. A norm
|y| moves by at most |Δy| ≤ √3 max |Δy_c|, and its own few roundings (three squares, two sums, a
square root) add 4u |y|; the largest value over frames moves by at most the largest per-frame move.

The inputs are a real rig's poses (CesiumMan's clip, posed and encoded as the bake does) and
its real skin, whose vertices repeat bones with zero weight, plus seeded random weights.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bonevat.accuracy import VertexSet, compiled_linear_clip_errors, linear_clip_errors, lod_inputs
from bonevat.decode import affine_components, vertex_blocks
from bonevat.encode.bones import ENCODERS
from bonevat.encode.halfs import to_half
from bonevat.encode.optweights import candidate_roundings
from bonevat.encode.optweights import rounding_errors as spec_rounding_errors
from bonevat.io.gltf_reader import read_gltf
from bonevat.kernels import skin as kernels
from bonevat.rig import build_character
from bonevat.sample import frame_grid, sample_deltas
from bonevat.stages.grids import linear_skin_norms as spec_skin_norms
from bonevat.stages.grids import mode_affines

ASSET = Path(__file__).resolve().parent / "assets" / "CesiumMan.glb"
U64 = 2.0**-53
U32 = 2.0**-24


def gamma(n: int, u: float) -> float:
    return n * u / (1 - n * u)


@pytest.fixture(scope="module")
def rig():
    """CesiumMan posed at 45 fps (more frames than one kernel pass), its skin strongest first."""
    scene = read_gltf(ASSET)
    character = build_character(scene)
    clip = scene.clips[0]
    deltas = sample_deltas(character, clip, frame_grid(clip, 45.0).times)
    assert len(deltas) > kernels.FRAMES_PER_PASS
    prims = [p for m in character.meshes for p in m.primitives]
    positions = np.concatenate([p.positions for p in prims])[::3]  # a third of them: enough, faster
    bones = np.concatenate([p.bones[:, :4] for p in prims]).astype(np.int64)[::3]
    weights = np.concatenate([p.weights[:, :4] for p in prims])[::3]
    order = np.argsort(-weights, axis=1, kind="stable")
    bones = np.take_along_axis(bones, order, axis=1)
    weights = np.take_along_axis(weights, order, axis=1)
    weights /= weights.sum(axis=1, keepdims=True)
    vs = VertexSet(positions, bones, weights, np.zeros(len(positions), np.int64))
    return character, deltas, vs


def _terms(vs: VertexSet, mats: np.ndarray, weights=None) -> np.ndarray:
    """(V, F) the largest over coordinates of Σ_i Σ_j |w_i M_{b_i}[c, j] (x, 1)_j|: S of each skin's
    sums. mats (F, B, 3, 4)."""
    w = vs.weights if weights is None else weights
    homo = np.abs(np.concatenate([vs.positions, np.ones((len(vs.positions), 1))], axis=1))
    gathered = np.abs(mats[:, vs.bones])  # (F, V, 4, 3, 4)
    s = np.einsum("fvicj,vj,vi->fvc", gathered, homo, np.abs(w))
    return s.max(axis=2).T


def test_rate_search_norms_match_the_numpy_skin(rig):
    """Both paths sum 16 products per coordinate (the numpy one in a BLAS product whose other terms
    are exact zeros, weights of a repeated bone summed first: one rounding more): within 2 γ_18 S,
    so the norms within √3 · 2 γ_18 S + 8u |y|."""
    character, deltas, vs = rig
    pivots = character.skeleton.pivots
    texels, _ = ENCODERS["lbs"](deltas, pivots)
    a, b = mode_affines("lbs", texels[:-1], pivots), mode_affines("lbs", texels[1:], pivots)
    delta = 0.5 * (a + b) - mode_affines("lbs", texels[:-1], pivots)
    want = spec_skin_norms(vs, delta)
    got = kernels.linear_skin_norms(vs.positions, vs.bones, vs.weights, delta)
    bound = np.sqrt(3) * 2 * gamma(18, U64) * _terms(vs, delta).max(axis=1) + 8 * U64 * want
    assert want.max() > 0
    assert np.all(np.abs(got - want) <= bound), f"{np.max(np.abs(got - want) / bound):.3g}× the bound"


def test_rate_search_norms_by_section_match_the_numpy_skin(rig):
    """The sections' search (per run of frame intervals, groups): the largest per vertex over each run,
    the same sums as above, so within the same bound per run; the kernel's run boundaries follow
    np.maximum.reduceat's (a run from each start up to the next, the last to the end)."""
    character, deltas, vs = rig
    pivots = character.skeleton.pivots
    texels, _ = ENCODERS["lbs"](deltas, pivots)
    a, b = mode_affines("lbs", texels[:-1], pivots), mode_affines("lbs", texels[1:], pivots)
    delta = 0.5 * (a + b) - mode_affines("lbs", texels[:-1], pivots)
    groups = np.array([0, 3, 4, 40, len(delta) - 1])  # runs across a kernel pass and of one interval
    want = spec_skin_norms(vs, delta, groups)
    got = kernels.linear_skin_norms(vs.positions, vs.bones, vs.weights, delta, groups)
    assert got.shape == want.shape == (len(vs.positions), len(groups))
    terms = _terms(vs, delta)
    per_run = np.maximum.reduceat(terms, groups, axis=1)
    bound = np.sqrt(3) * 2 * gamma(18, U64) * per_run + 8 * U64 * want
    assert np.all(want.max(axis=0) > 0)
    assert np.all(np.abs(got - want) <= bound), f"{np.max(np.abs(got - want) / bound):.3g}× the bound"


def test_rate_search_norms_run_by_run_are_the_whole_measure_s(rig):
    """skin_norms_by_run (each vertex over the runs asked of it alone: the sections' block shares) is
    linear_skin_norms by run, bit for bit where asked (the same sums per frame, maxima taken over the
    same frames), zero elsewhere; runs across a kernel pass, of one frame and of none."""
    character, deltas, vs = rig
    pivots = character.skeleton.pivots
    texels, _ = ENCODERS["lbs"](deltas, pivots)
    a, b = mode_affines("lbs", texels[:-1], pivots), mode_affines("lbs", texels[1:], pivots)
    delta = 0.5 * (a + b) - mode_affines("lbs", texels[:-1], pivots)
    groups = np.array([2, 3, 4, 4, 40, len(delta) - 1])  # frames before the first are left out
    want = np.random.default_rng(5).random((len(vs.positions), len(groups))) < 0.3
    want[0] = True
    whole = kernels.linear_skin_norms(vs.positions, vs.bones, vs.weights, delta, groups)
    got = kernels.skin_norms_by_run(vs.positions, vs.bones, vs.weights, delta, groups, want)
    assert np.array_equal(got[want], whole[want]) and not got[~want].any()
    assert got[want].any() and not whole[:, 2].any()  # measured, and the run of no frames zero


@pytest.mark.parametrize("steps", [1, 4])
def test_weight_rounding_errors_match_the_numpy_chooser(rig, steps):
    """Each influence's point D_k x is a sum of 4 products, the candidate's error Σ_k s_k (P_k − P_3)
    3 more: within γ_8 Σ_k |s_k| (A_k + A_3) of exact on either path (A_k = Σ_j |D_k[c, j] x_j|), so
    the paths within √3 · 2 γ_10 of that plus 8u |e|."""
    _, deltas, vs = rig
    rng = np.random.default_rng(7)
    weights = np.sort(rng.dirichlet([4.0, 2.0, 1.0, 1.0], len(vs.weights)), axis=1)[:, ::-1]
    counts, valid = candidate_roundings(weights, 8, steps)
    want = spec_rounding_errors(vs.positions, vs.bones, weights, counts, deltas, steps=steps)
    got = kernels.rounding_errors(vs.positions, vs.bones, weights, counts, deltas, steps=steps)
    s = np.abs(counts / float(steps * 255) - weights[:, None, :])[..., :3]  # (V, C, 3)
    homo = np.abs(np.concatenate([vs.positions, np.ones((len(vs.positions), 1))], axis=1))
    a = np.einsum("fvicj,vj->vifc", np.abs(deltas[:, vs.bones, :3, :]), homo).max(axis=(2, 3))  # (V, 4)
    scale = np.einsum("vck,vk->vc", s, a[:, :3] + a[:, 3:])
    bound = np.sqrt(3) * 2 * gamma(10, U64) * scale + 8 * U64 * want
    assert want[valid].max() > 0
    assert np.all(np.abs(got - want) <= bound), f"{np.max(np.abs(got - want) / bound):.3g}× the bound"


def test_accuracy_pass_matches_the_numpy_products(rig):
    """The numpy pass multiplies float32 weight rows (n, 4U) by float32 per-bone matrices, U the
    block's bones: each coordinate a float32 sum of 4U products of inputs rounded once each, within
    (4U + 3) u₃₂ S of exact; the kernel's float32 sum of 16 such products within 19 u₃₂ S. The paths
    agree within (4U + 22) u₃₂ S per coordinate (S over the kinds a figure adds: 1 for fit and drift,
    3 for the decoded bounds; the LOD figure's two products of 4U terms each, 8U + 30), the distances
    within √3 times that plus 4 u₃₂ |y|."""
    character, deltas, vs = rig
    pivots = character.skeleton.pivots
    texels, _ = ENCODERS["lbs"](deltas, pivots)
    stored = {
        "half": (to_half(texels), to_half(pivots)),
        "float": (texels.astype(np.float32), pivots.astype(np.float32)),
    }
    offsets = np.array([0, len(vs.positions)])
    want = linear_clip_errors(vs, deltas, texels, pivots, stored, offsets)
    got = compiled_linear_clip_errors(vs, deltas, texels, pivots, stored, offsets)
    used = max(len(u) for _, u in vertex_blocks(vs.bones, vs.weights))
    nb = len(pivots)
    exact = deltas[:, :nb, :3, :]
    fitted = np.moveaxis(affine_components("lbs", texels, pivots), (0, 1), (2, 3))
    s_exact, s_fit = _terms(vs, exact), _terms(vs, fitted - exact)
    per = (4 * used + 22) * U32
    fit_bound = np.sqrt(3) * per * s_fit.max(axis=1) + 4 * U32 * want["half"].fit
    assert np.all(np.abs(got["half"].fit - want["half"].fit) <= fit_bound)
    for p, (tx, pv) in stored.items():
        drift = np.moveaxis(affine_components("lbs", tx, pv[:nb]), (0, 1), (2, 3)) - fitted
        s_drift = _terms(vs, drift)
        bound = np.sqrt(3) * per * s_drift.max(axis=1) + 4 * U32 * want[p].stored
        assert want[p].stored.max() > 0
        assert np.all(np.abs(got[p].stored - want[p].stored) <= bound), p
        reach = per * (s_exact + s_fit + s_drift).max() + 4 * U32 * np.abs(want[p].bounds_max).max()
        np.testing.assert_allclose(got[p].bounds_min, want[p].bounds_min, rtol=0, atol=reach)
        np.testing.assert_allclose(got[p].bounds_max, want[p].bounds_max, rtol=0, atol=reach)
        assert got[p].loop_gap == want[p].loop_gap
    for k, (sel, bk, wk) in lod_inputs(vs, "lbs").items():
        w_full = np.zeros((len(sel), 4))
        w_full[:, : bk.shape[1]] = wk
        sub = VertexSet(vs.positions[sel], vs.bones[sel], vs.weights[sel], vs.mesh_of_vertex[sel])
        s_lod = _terms(sub, exact, np.abs(w_full - vs.weights[sel])) + _terms(sub, fitted - exact, w_full)
        lod_want, lod_got = want["half"].lod[k][sel], got["half"].lod[k][sel]
        bound = np.sqrt(3) * (8 * used + 30) * U32 * s_lod.max(axis=1) + 4 * U32 * lod_want
        assert lod_want.max() > 0
        assert np.all(np.abs(lod_got - lod_want) <= bound), f"LOD {k}"


def _pass_inputs(kinds: int, frames: int, seed: int):
    """A small random skin (some zero weights) and a float32 pass table (B, 4, kinds, 3, frames) with
    one NaN entry, for the passes' bit-for-bit checks."""
    rng = np.random.default_rng(seed)
    v, b = 40, 5
    positions = rng.normal(size=(v, 3))
    bones = rng.integers(0, b, size=(v, 4))
    weights = rng.dirichlet([3.0, 2.0, 1.0, 1.0], v)
    weights[::3, 2:] = 0.0
    table = rng.normal(size=(b, 4, kinds, 3, frames)).astype(np.float32)
    table[2, 1, min(1, kinds - 1), 0, frames // 2] = np.nan
    return positions, bones, weights, table


def _float32_skin(positions, bones, weights, table, v, kind, frames, weight_of=None, bone_of=None):
    """(3, frames) float32 Σ_i w_i table[b_i, kind] (x_v, 1) as numpy's float32 operations give it,
    influence by influence in the kernels' order (((m0 wx + m1 wy) + m2 wz) + m3 w), zero weights
    skipped."""
    acc = np.zeros((3, frames), np.float32)
    ws = weights[v] if weight_of is None else weight_of
    bs = bones[v] if bone_of is None else bone_of
    x, y, z = positions[v]
    for w, b in zip(ws, bs, strict=True):
        if w == 0.0:
            continue
        wx, wy, wz, w1 = np.float32(w * x), np.float32(w * y), np.float32(w * z), np.float32(w)
        m = table[b, :, kind]
        acc += ((m[0] * wx + m[1] * wy) + m[2] * wz) + m[3] * w1
    return acc


def _largest(sq: np.ndarray, start: float) -> float:
    """The frame scan's maximum: NaN squares passed over (np.fmax), from ``start``."""
    return float(np.fmax.reduce(np.append(sq, start)))


@pytest.mark.parametrize("frames", [23, 64])
def test_accuracy_pass_figures_are_its_float32_frames_bit_for_bit(frames):
    """:func:`kernels._clip_pass` and :func:`kernels._lod_pass` reduce each vertex's per-frame float32
    skins to maxima and bounds in interleaved lanes: every figure must be exactly the largest (or
    smallest) of the per-frame values that numpy's float32 operations give in the same order, NaN
    frames passed over as a scan in frame order passes them, over a frame count that leaves a tail
    (23) and a whole pass (64). Equality, not a bound: the same roundings either way."""
    kinds = 4
    positions, bones, weights, table = _pass_inputs(kinds, frames, 11)
    v = len(positions)
    order = np.lexsort(bones.T[::-1])
    fit, drift = np.zeros(v), np.zeros((kinds - 2, v))
    vlo, vhi = np.full((kinds - 2, v, 3), np.inf), np.full((kinds - 2, v, 3), -np.inf)
    kernels._clip_pass(positions, bones, weights, order, table, fit, drift, vlo, vhi)

    def sq(a):
        return (a[0].astype(np.float64) ** 2 + a[1].astype(np.float64) ** 2) + a[2].astype(np.float64) ** 2

    for i in range(v):
        y = [_float32_skin(positions, bones, weights, table, i, k, frames) for k in range(kinds)]
        assert fit[i] == _largest(sq(y[1]), 0.0)
        for p in range(kinds - 2):
            assert drift[p, i] == _largest(sq(y[2 + p]), 0.0)
            decoded = ((y[0] + y[1]) + y[2 + p]).astype(np.float64)
            assert np.array_equal(vlo[p, i], np.fmin.reduce(decoded, axis=1))
            assert np.array_equal(vhi[p, i], np.fmax.reduce(decoded, axis=1))
    assert np.isfinite(fit).all() and fit.max() > 0
    sel = np.flatnonzero(weights[:, 1:].any(axis=1))
    lod_bones = np.ascontiguousarray(bones[sel, :1])
    lod_weights = np.ones((len(sel), 1))
    out = np.zeros(len(sel))
    kernels._lod_pass(positions, bones, weights, sel, lod_bones, lod_weights, table, out)
    for s, i in enumerate(sel):
        change = np.append(lod_weights[s], np.zeros(3)) - weights[i]
        y = _float32_skin(positions, bones, weights, table, i, 0, frames, change)
        y += _float32_skin(positions, bones, weights, table, i, 1, frames, lod_weights[s], lod_bones[s])
        assert out[s] == _largest(sq(y), 0.0)


@pytest.mark.parametrize("frames", [23, 64])
def test_chooser_rounding_pass_is_its_float64_frames_bit_for_bit(frames):
    """:func:`kernels._rounding_pass`: each candidate's worst square over the frames must be exactly
    the largest of the per-frame float64 values numpy's operations give in the kernel's order (points
    ((m0 x + m1 y) + m2 z) + m3, their differences from the fourth influence's, the error
    (s0 P0 + s1 P1) + s2 P2, its square (e0² + e1²) + e2²), NaN frames passed over."""
    positions, bones, _, table32 = _pass_inputs(1, frames, 5)
    table = np.ascontiguousarray(table32[:, :, 0].transpose(0, 2, 1, 3).astype(np.float64))  # (B, 3, 4, F)
    rng = np.random.default_rng(3)
    s = rng.normal(size=(len(positions), 6, 3)) * 1e-3
    worst = np.zeros((len(positions), 6))
    kernels._rounding_pass(positions, bones, s, np.arange(len(positions)), table, worst)
    for v in range(len(positions)):
        x, y, z = positions[v]
        pts = [
            ((table[b, :, 0] * x + table[b, :, 1] * y) + table[b, :, 2] * z) + table[b, :, 3]
            for b in bones[v]
        ]
        d = [pts[i] - pts[3] for i in range(3)]
        for k in range(6):
            e = (s[v, k, 0] * d[0] + s[v, k, 1] * d[1]) + s[v, k, 2] * d[2]
            assert worst[v, k] == _largest((e[0] * e[0] + e[1] * e[1]) + e[2] * e[2], 0.0)
    assert np.isnan(table).any() and worst.max() > 0
