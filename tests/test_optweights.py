"""8-bit weights rounded for positions (bonevat.encode.optweights): per vertex, the valid rounding
whose skin over the sampled poses lies nearest the exact-weight skin."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ASSET_NAMES, asset

from bonevat.accuracy import frames_per_chunk
from bonevat.bake import bake
from bonevat.combine import combine
from bonevat.decode import skin_matrices
from bonevat.encode.layout import influence_layout_for
from bonevat.encode.optweights import candidate_roundings, choose_roundings, rounding_errors
from bonevat.encode.skin import quantize_weights, strongest_influences
from bonevat.output import write_bake
from bonevat.sample import frame_grid, sample_deltas
from bonevat.stages.skins import encode_meshes
from bonevat.verify import DEFAULT_TOLERANCE, P99_SHARE, verify

EPS64 = float(np.finfo(np.float64).eps)
#: Two float64 skins of the same vertex (4 influences: a 3 × 4 blend of 4 matrices, then applied)
#: differ from their exact values by a few ulps of the largest coordinate each: 16 ulps bound it.
SKIN_ULPS = 16


def _counts(color: np.ndarray) -> np.ndarray:
    """COLOR_0 → (V, 4) int64 counts, q3 = 255 − (q0 + q1 + q2) as the decoder's w3 = 1 − Σ."""
    c = color[:, :3].astype(np.int64)
    return np.concatenate([c, 255 - c.sum(axis=1, keepdims=True)], axis=1)


def _worst(positions, bones, weights, exact_weights, deltas) -> np.ndarray:
    """(V,) worst distance over the frames of the float64 skin with ``weights`` from the exact one."""
    worst = np.zeros(len(positions))
    chunk = frames_per_chunk(len(positions))
    for f0 in range(0, len(deltas), chunk):
        d = deltas[f0 : f0 + chunk]
        a = skin_matrices(positions, bones, weights, d)
        b = skin_matrices(positions, bones, exact_weights, d)
        worst = np.maximum(worst, np.linalg.norm(a - b, axis=-1).max(axis=0))
    return worst


@pytest.fixture(scope="module")
def encodings():
    """Per shared asset: (character, sampled deltas, largest-remainder meshes, chosen meshes)."""
    out = {}
    for name in ASSET_NAMES:
        character = combine([asset(name)])
        deltas = np.concatenate(
            [sample_deltas(character, c, frame_grid(c, 30.0).times) for c in character.scene.clips]
        )
        layout = influence_layout_for(character.skeleton.count)
        lr, _, _ = encode_meshes(character, layout)
        chosen, _, _ = encode_meshes(character, layout, 8, deltas)
        out[name] = (character, deltas, lr, chosen)
    return out


def _primitives(encodings, name):
    character, deltas, lr, chosen = encodings[name]
    for mesh, m_lr, m_ch in zip(character.meshes, lr, chosen, strict=True):
        for bp, p_lr, p_ch in zip(mesh.primitives, m_lr.primitives, m_ch.primitives, strict=True):
            b, w, _ = strongest_influences(bp.bones, bp.weights)
            yield (
                mesh.name,
                bp.positions,
                b,
                w,
                _counts(p_lr.attributes["COLOR_0"]),
                _counts(p_ch.attributes["COLOR_0"]),
                deltas,
            )


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_the_chosen_rounding_never_moves_a_vertex_further_than_largest_remainder(encodings, name):
    """Every vertex's worst error over the sampled poses, measured by skinning the decoded counts
    (float64, w3 = 1 − Σ), is at most largest remainder's (up to float64 rounding of two skins)."""
    improved = 0
    for mesh, pos, b, w, q_lr, q_ch, deltas in _primitives(encodings, name):
        scale = float(np.abs(skin_matrices(pos, b, w, deltas[:1])).max(initial=0.0)) + 1.0
        slack = SKIN_ULPS * EPS64 * scale * 2
        e_lr = _worst(pos, b, q_lr / 255.0, w, deltas)
        e_ch = _worst(pos, b, q_ch / 255.0, w, deltas)
        assert np.all(e_ch <= e_lr + slack), (mesh, float((e_ch - e_lr).max()))
        improved += int(np.sum(e_ch < e_lr - slack))
        # a vertex with two influences has one free weight: its nearest rounding is largest remainder's
        two = np.sum(w > 0, axis=1) <= 2
        assert np.array_equal(q_ch[two, 1], q_lr[two, 1]), mesh
    if name == "Soldier":  # the check can fail: largest remainder is strictly worse on some vertices
        assert improved > 0


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_the_chosen_rounding_is_a_valid_encoding(encodings, name):
    """Σ of the three stored ≤ 255 (w3 ≥ 0), the four counts non-increasing (strongest first, what
    the influence LOD keeps), each weight, the implied w3 too, within one 8-bit step of the exact one."""
    for mesh, _, _, w, _, q, _ in _primitives(encodings, name):
        assert np.all(q[:, 3] >= 0), mesh
        assert np.all(np.diff(q, axis=1) <= 0), mesh
        assert np.all(np.abs(q - 255.0 * w) < 1.0), mesh


def test_random_weights_and_poses_keep_a_valid_encoding_and_never_lose():
    """Random strongest-first weights with near-ties, random affine poses: the same properties, and
    the chooser's pick is at most largest remainder's error on every vertex."""
    rng = np.random.default_rng(11)
    v, bones_count, frames = 4000, 6, 7
    w = -np.sort(-rng.dirichlet(np.ones(4) * 0.6, size=v), axis=1)
    tie = rng.random(v) < 0.3
    w[tie, 2] = w[tie, 1] - rng.random(tie.sum()) * 0.3 / 255
    w = -np.sort(-np.maximum(w, 0.0), axis=1)
    w /= w.sum(axis=1, keepdims=True)
    b = np.stack([rng.permutation(bones_count)[:4] for _ in range(v)])
    pos = rng.normal(size=(v, 3))
    deltas = np.tile(np.eye(4), (frames, bones_count, 1, 1))
    deltas[..., :3, :] += 0.3 * rng.normal(size=(frames, bones_count, 3, 4))
    q = choose_roundings(pos, b, w, deltas).astype(np.int64)
    q = np.concatenate([q[:, :3], 255 - q[:, :3].sum(axis=1, keepdims=True)], axis=1)
    lr = quantize_weights(w).astype(np.int64)
    assert np.all(q[:, 3] >= 0) and np.all(np.diff(q, axis=1) <= 0)
    assert np.all(np.abs(q - 255.0 * w) < 1.0)
    e_ch, e_lr = _worst(pos, b, q / 255.0, w, deltas), _worst(pos, b, lr / 255.0, w, deltas)
    slack = SKIN_ULPS * EPS64 * 10.0
    assert np.all(e_ch <= e_lr + slack)
    assert np.sum(e_ch < e_lr - slack) > v // 10  # the check can fail: largest remainder often loses


def test_rounding_errors_are_the_distances_of_the_decoded_skins():
    """Every candidate's worst error, taken from the differences of the influences' points to the
    fourth's, is the worst distance of the float64 skin with its decoded weights from the exact one."""
    rng = np.random.default_rng(5)
    v, bones_count, frames = 300, 5, 40  # 40 frames: several chunks at a small budget
    w = -np.sort(-rng.dirichlet(np.ones(4), size=v), axis=1)
    b = np.stack([rng.permutation(bones_count)[:4] for _ in range(v)])
    pos = rng.normal(size=(v, 3))
    deltas = np.tile(np.eye(4), (frames, bones_count, 1, 1))
    deltas[..., :3, :] += 0.3 * rng.normal(size=(frames, bones_count, 3, 4))
    counts, _ = candidate_roundings(w)
    err = rounding_errors(pos, b, w, counts, deltas, budget=v * 7)
    for c in range(counts.shape[1]):
        direct = _worst(pos, b, counts[:, c] / 255.0, w, deltas)
        assert np.allclose(err[:, c], direct, rtol=0, atol=SKIN_ULPS * EPS64 * 10.0), c


def test_no_8_bit_count_moves_a_visor_vertex_less_at_any_frame(encodings):
    """What the xfail below rests on: Soldier's visor vertices all have two influences (Head and
    Neck), so the skin's error is |q0/255 − w0| · |(D_0 − D_1) x| at every frame, and the stored
    count is, at every sampled frame, the best of all 256."""
    for mesh, pos, b, w, _, q, deltas in _primitives(encodings, "Soldier"):
        if mesh != "vanguard_visor":
            continue
        assert np.all(np.sum(w > 0, axis=1) == 2)
        x = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
        apart = np.einsum("fvij,vj->fvi", deltas[:, b[:, 0], :3] - deltas[:, b[:, 1], :3], x)
        dist = np.linalg.norm(apart, axis=-1)  # (F, V)
        stored = np.abs(q[:, 0] / 255.0 - w[:, 0])[None] * dist
        every = np.abs(np.arange(256)[:, None] / 255.0 - w[None, :, 0])  # (256, V)
        best = every.min(axis=0)[None] * dist
        assert np.all(stored <= best + SKIN_ULPS * EPS64 * (dist + 1.0))
        assert np.array_equal(q[:, 1], 255 - q[:, 0])  # nothing given to a third influence


@pytest.fixture(scope="module")
def soldier_report(tmp_path_factory):
    out = write_bake(bake(asset("Soldier")), tmp_path_factory.mktemp("optweights") / "s")
    return verify(out, midpoints=False)


def test_soldier_body_meets_the_budget_with_8_bit_weights(soldier_report):
    """vanguard_Mesh (3 and 4 influences on most vertices) meets max ≤ 2e-3 and p99 ≤ 5e-4 of its
    diagonal at every clip's sampled frames."""
    for clip in soldier_report.clips:
        for m in clip.meshes:
            if m.name == "vanguard_Mesh":
                assert m.frames.max_rel_error <= DEFAULT_TOLERANCE, clip.name
                assert m.frames.p99_rel_error <= DEFAULT_TOLERANCE * P99_SHARE, clip.name


@pytest.mark.xfail(
    strict=True,
    reason="issue 13: vanguard_visor's vertices all have two influences (Head, Neck); their one free "
    "weight is already the nearest 1/255 at every frame (test above), and no third bone's counts help "
    "(bench/bench_weights.py): its p99 stays 8.0e-4 in Run. One more bit for w0 gives 4.5e-4",
)
def test_soldier_verify_p99_meets_the_budget_with_8_bit_weights(soldier_report):
    o = soldier_report.overall()
    assert o["p99_rel_error"] <= DEFAULT_TOLERANCE * P99_SHARE
    assert o["max_rel_error"] <= DEFAULT_TOLERANCE
