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


#: compact7's w0 grid: 1/1020, four steps to an 8-bit step (w0's two low bits)
FINE = 4
TOP = 255 * FINE


def _counts(attributes: dict) -> np.ndarray:
    """A compact7 primitive's attributes → (V, 4) int64 decoded counts of 1/1020, read from the bytes
    and integers stored (the decoder's arithmetic in exact integers): w0 = (4r + e) / 1020,
    w1 = (4g − e) / 1020, w2 = 4b / 1020, w3 = 1 − Σ, e = (alpha >> 7) + 2 · (TEXCOORD_1.x >> 10)."""
    color = attributes["COLOR_0"].astype(np.int64)
    e = (color[:, 3] >> 7) + 2 * (attributes["TEXCOORD_1"][:, 0].astype(np.int64) >> 10)
    q = FINE * color[:, :3]
    q[:, 0] += e
    q[:, 1] -= e
    return np.concatenate([q, TOP - q.sum(axis=1, keepdims=True)], axis=1)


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
                _counts(p_lr.attributes),
                _counts(p_ch.attributes),
                deltas,
            )


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_the_chosen_rounding_never_moves_a_vertex_further_than_largest_remainder(encodings, name):
    """Every vertex's worst error over the sampled poses, measured by skinning the decoded counts
    (float64, w3 = 1 − Σ), is at most largest remainder's (up to float64 rounding of two skins); a
    vertex with two influences has one free weight, whose nearest count of 1/1020 is the best at
    every frame: the chosen one moves it no further than that."""
    improved = 0
    for mesh, pos, b, w, q_lr, q_ch, deltas in _primitives(encodings, name):
        scale = float(np.abs(skin_matrices(pos, b, w, deltas[:1])).max(initial=0.0)) + 1.0
        slack = SKIN_ULPS * EPS64 * scale * 2
        assert np.all(q_lr % FINE == 0), mesh  # largest remainder: the 8-bit grid, no low bits
        e_lr = _worst(pos, b, q_lr / TOP, w, deltas)
        e_ch = _worst(pos, b, q_ch / TOP, w, deltas)
        assert np.all(e_ch <= e_lr + slack), (mesh, float((e_ch - e_lr).max()))
        improved += int(np.sum(e_ch < e_lr - slack))
        two = np.sum(w > 0, axis=1) <= 2
        near = np.zeros((int(two.sum()), 4))
        near[:, 0] = np.rint(TOP * w[two, 0]) / TOP
        near[:, 1] = 1.0 - near[:, 0]
        e_near = _worst(pos[two], b[two], near, w[two], deltas)
        assert np.all(e_ch[two] <= e_near + slack), mesh
    if name == "Soldier":  # the check can fail: largest remainder is strictly worse on some vertices
        assert improved > 0


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_the_chosen_rounding_is_a_valid_encoding(encodings, name):
    """Σ of the three stored ≤ 1 (w3 ≥ 0), w1 ≥ 0, the four counts non-increasing (strongest first,
    what the influence LOD keeps), each weight, the implied w3 too, within one 8-bit step of the
    exact one; w0 + w1, w2 and w3 on the 8-bit grid (the low bits move weight from w1 to w0 only)."""
    fine = 0
    for mesh, _, _, w, _, q, _ in _primitives(encodings, name):
        assert np.all(q[:, 3] >= 0) and np.all(q[:, 1] >= 0), mesh
        assert np.all(np.diff(q, axis=1) <= 0), mesh
        assert np.all(np.abs(q - TOP * w) < FINE), mesh
        assert np.all((q[:, 0] + q[:, 1]) % FINE == 0) and np.all(q[:, 2:] % FINE == 0), mesh
        fine += int(np.sum(q[:, 0] % FINE != 0))
    assert fine > 0  # the check can fail: the low bits are used


@pytest.mark.parametrize("steps", [1, FINE])
def test_random_weights_and_poses_keep_a_valid_encoding_and_never_lose(steps):
    """Random strongest-first weights with near-ties, random affine poses: the same properties, and
    the chooser's pick is at most largest remainder's error on every vertex; with w0's finer grid
    (steps 4) the stored counts and low bits decode to the chosen weights."""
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
    stored, low = choose_roundings(pos, b, w, deltas, steps=steps)
    assert stored.dtype == np.uint8 and np.all(low < steps)
    q = steps * stored[:, :3].astype(np.int64)
    q[:, 0] += low
    q[:, 1] -= low
    q = np.concatenate([q, 255 * steps - q.sum(axis=1, keepdims=True)], axis=1)
    lr = quantize_weights(w).astype(np.int64)
    assert np.all(q[:, 3] >= 0) and np.all(q[:, 1] >= 0) and np.all(np.diff(q, axis=1) <= 0)
    assert np.all(np.abs(q - 255.0 * steps * w) < steps)
    e_ch, e_lr = _worst(pos, b, q / (255.0 * steps), w, deltas), _worst(pos, b, lr / 255.0, w, deltas)
    slack = SKIN_ULPS * EPS64 * 10.0
    assert np.all(e_ch <= e_lr + slack)
    assert np.sum(e_ch < e_lr - slack) > v // 10  # the check can fail: largest remainder often loses
    if steps > 1:
        assert np.any(low > 0)


@pytest.mark.parametrize("steps", [1, FINE])
def test_rounding_errors_are_the_distances_of_the_decoded_skins(steps):
    """Every candidate's worst error, taken from the differences of the influences' points to the
    fourth's, is the worst distance of the float64 skin with its decoded weights from the exact one."""
    rng = np.random.default_rng(5)
    v, bones_count, frames = 300, 5, 40  # 40 frames: several chunks at a small budget
    w = -np.sort(-rng.dirichlet(np.ones(4), size=v), axis=1)
    b = np.stack([rng.permutation(bones_count)[:4] for _ in range(v)])
    pos = rng.normal(size=(v, 3))
    deltas = np.tile(np.eye(4), (frames, bones_count, 1, 1))
    deltas[..., :3, :] += 0.3 * rng.normal(size=(frames, bones_count, 3, 4))
    counts, _ = candidate_roundings(w, steps=steps)
    assert counts.shape[1] == 1 + 8 * steps
    err = rounding_errors(pos, b, w, counts, deltas, budget=v * 7, steps=steps)
    for c in range(counts.shape[1]):
        direct = _worst(pos, b, counts[:, c] / (255.0 * steps), w, deltas)
        assert np.allclose(err[:, c], direct, rtol=0, atol=SKIN_ULPS * EPS64 * 10.0), c


def test_no_count_of_w0s_grid_moves_a_visor_vertex_less_at_any_frame(encodings):
    """Soldier's visor vertices all have two influences (Head and Neck), so the skin's error is
    |q0/1020 − w0| · |(D_0 − D_1) x| at every frame, and the stored count is, at every sampled frame,
    the best of all 1021; the 8-bit grid alone (its best of 256) is what kept the visor over budget."""
    for mesh, pos, b, w, _, q, deltas in _primitives(encodings, "Soldier"):
        if mesh != "vanguard_visor":
            continue
        assert np.all(np.sum(w > 0, axis=1) == 2)
        x = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
        apart = np.einsum("fvij,vj->fvi", deltas[:, b[:, 0], :3] - deltas[:, b[:, 1], :3], x)
        dist = np.linalg.norm(apart, axis=-1)  # (F, V)
        stored = np.abs(q[:, 0] / TOP - w[:, 0])[None] * dist
        every = np.abs(np.arange(TOP + 1)[:, None] / TOP - w[None, :, 0])  # (1021, V)
        best = every.min(axis=0)[None] * dist
        assert np.all(stored <= best + SKIN_ULPS * EPS64 * (dist + 1.0))
        assert np.array_equal(q[:, 1], TOP - q[:, 0])  # nothing given to a third influence
        assert np.any(q[:, 0] % FINE != 0)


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


def test_soldier_verify_meets_the_budget_on_every_mesh_with_8_bit_weights(soldier_report):
    """Every mesh, the visor too (two influences on every vertex: w0 on its 1/1020 grid), meets max
    ≤ 2e-3 and p99 ≤ 5e-4 of its own diagonal at every clip's sampled frames, as verify reports."""
    for clip in soldier_report.clips:
        for m in clip.meshes:
            assert m.frames.max_rel_error <= DEFAULT_TOLERANCE, (clip.name, m.name)
            assert m.frames.p99_rel_error <= DEFAULT_TOLERANCE * P99_SHARE, (clip.name, m.name)
    o = soldier_report.overall()
    assert o["p99_rel_error"] <= DEFAULT_TOLERANCE * P99_SHARE
    assert o["max_rel_error"] <= DEFAULT_TOLERANCE


def test_screening_long_clips_keeps_never_losing_on_every_pose():
    """More poses than SCREEN_AFTER: the candidates are screened on some of them and the finalists
    measured on all, so the pick is still at most largest remainder's worst error over every pose,
    and still beats it on many vertices."""
    from bonevat.encode import optweights

    rng = np.random.default_rng(12)
    v, bones_count, frames = 1000, 6, optweights.SCREEN_AFTER + optweights.SCREEN_POSES
    w = -np.sort(-rng.dirichlet(np.ones(4) * 0.6, size=v), axis=1)
    b = np.stack([rng.permutation(bones_count)[:4] for _ in range(v)])
    pos = rng.normal(size=(v, 3))
    deltas = np.tile(np.eye(4), (frames, bones_count, 1, 1))
    deltas[..., :3, :] += 0.3 * rng.normal(size=(frames, bones_count, 3, 4))
    stored, low = choose_roundings(pos, b, w, deltas, steps=FINE)
    q = FINE * stored[:, :3].astype(np.int64)
    q[:, 0] += low
    q[:, 1] -= low
    q = np.concatenate([q, 255 * FINE - q.sum(axis=1, keepdims=True)], axis=1)
    lr = quantize_weights(w).astype(np.int64)
    e_ch, e_lr = _worst(pos, b, q / (255.0 * FINE), w, deltas), _worst(pos, b, lr / 255.0, w, deltas)
    slack = SKIN_ULPS * EPS64 * 10.0
    assert np.all(e_ch <= e_lr + slack)
    assert np.sum(e_ch < e_lr - slack) > v // 10
