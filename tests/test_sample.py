"""Curves, hierarchies and the sampler against values computed by hand."""

from __future__ import annotations

import numpy as np
import pytest
from rigs import axis_angle, chain_rig, strip_mesh

from bonevat.anim.curves import evaluate
from bonevat.anim.transforms import compose_trs, quat_to_matrix
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.io.gltf_reader import read_gltf
from bonevat.model import Channel
from bonevat.rig import build_character
from bonevat.sample import frame_grid, sample_deltas

# float32 keyframes read back into float64: values agree to float32 rounding
F32 = 4 * float(np.finfo(np.float32).eps)


def _load(tmp_path, builder: GltfBuilder):
    path = tmp_path / "rig.glb"
    path.write_bytes(builder.glb())
    scene = read_gltf(path)
    return scene, build_character(scene)


def test_step_holds_each_key_until_the_next():
    ch = Channel(
        0, "translation", "STEP", np.array([0.0, 1.0, 2.0]), np.array([[0.0, 0, 0], [1.0, 0, 0], [5.0, 0, 0]])
    )
    got = evaluate(ch, np.array([-1.0, 0.0, 0.5, 1.0, 1.999, 2.0, 3.0]))[:, 0]
    np.testing.assert_array_equal(got, [0, 0, 0, 1, 1, 5, 5])


def test_linear_rotation_is_a_slerp_at_constant_angular_speed():
    ch = Channel(0, "rotation", "LINEAR", np.array([0.0, 1.0]), axis_angle([0, 0, 1], [0.0, np.pi * 0.9]))
    q = evaluate(ch, np.array([0.25, 0.5]))
    angle = 2 * np.arctan2(np.linalg.norm(q[:, :3], axis=1), q[:, 3])
    # nlerp would give a different angle at u = 0.25 for a 162° arc
    np.testing.assert_allclose(angle, [0.25 * np.pi * 0.9, 0.5 * np.pi * 0.9], atol=1e-12)


def test_linear_rotation_takes_the_short_arc():
    q0 = axis_angle([0, 0, 1], 0.1)
    q1 = -axis_angle([0, 0, 1], 0.3)  # same rotation, opposite hemisphere
    ch = Channel(0, "rotation", "LINEAR", np.array([0.0, 1.0]), np.stack([q0, q1]))
    q = evaluate(ch, np.array([0.5]))[0]
    np.testing.assert_allclose(quat_to_matrix(q), quat_to_matrix(axis_angle([0, 0, 1], 0.2)), atol=1e-12)


def test_cubicspline_matches_the_hermite_formula():
    # keys at t = 0 and 2; p0 = 0, p1 = 1; out-tangent of key 0 = 0.5, in-tangent of key 1 = 0
    values = np.array([[[9.0], [0.0], [0.5]], [[0.0], [1.0], [9.0]]])  # (in, value, out) per key
    ch = Channel(0, "translation", "CUBICSPLINE", np.array([0.0, 2.0]), values)
    # u = 0.5, dt = 2: h10·dt·m0 + h01·p1 = 0.125·2·0.5 + 0.5·1 = 0.625
    np.testing.assert_allclose(evaluate(ch, np.array([1.0, 0.0, 2.0, 5.0]))[:, 0], [0.625, 0.0, 1.0, 1.0])


def test_cubicspline_rotation_is_normalised():
    q = axis_angle([0, 1, 0], [0.0, 1.5])
    tangents = np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    ch = Channel(0, "rotation", "CUBICSPLINE", np.array([0.0, 1.0]), np.stack([tangents, q, tangents], 1))
    np.testing.assert_allclose(np.linalg.norm(evaluate(ch, np.linspace(0, 1, 7)), axis=1), 1.0, atol=1e-12)


def test_deep_hierarchy_accumulates_rotations(tmp_path):
    n, theta, length = 40, 0.05, 0.25
    b, nodes = chain_rig(n, length, clip=False)
    t = np.array([0.0, 1.0])
    b.animation("curl", [(j, "rotation", "LINEAR", t, axis_angle([0, 0, 1], [0.0, theta])) for j in nodes])
    scene, ch = _load(tmp_path, b)
    d = sample_deltas(ch, scene.clips[0], np.array([1.0]))[0]
    k = np.arange(n)
    # joint k sits at Σ_{i=1..k} L·(-sin iθ, cos iθ) and is rotated by (k+1)θ
    ang = np.arange(1, n) * theta
    steps = np.stack([-np.sin(ang), np.cos(ang)], 1) * length
    origin = np.vstack([[0.0, 0.0], np.cumsum(steps, 0)])
    offset = np.stack([np.cos((k + 1) * theta), np.sin((k + 1) * theta)], 1) * 0.1
    vertex = np.stack([np.full(n, 0.1), k * length, np.zeros(n), np.ones(n)], 1)
    moved = np.einsum("kij,kj->ki", d, vertex)
    np.testing.assert_allclose(moved[:, :2], origin + offset, atol=n * F32)
    np.testing.assert_allclose(moved[:, 2], 0.0, atol=n * F32)


def test_matrix_nodes_and_missing_inverse_binds(tmp_path):
    b = GltfBuilder()
    rest = compose_trs(np.array([1.0, 2.0, 3.0]), axis_angle([1, 1, 0], 0.7), np.array([2.0, 2.0, 2.0]))
    group = b.node("group", matrix=rest.T)  # glTF matrices are column-major
    j0 = b.node("j0", group, translation=[0, 1, 0])
    mesh = b.mesh("m", [strip_mesh(b, [[0, 0, 0, 0]], [[1, 0, 0, 0]], np.array([[0.5, 0.0, 0.0]]))])
    b.node("m", mesh=mesh, skin=0)
    b.skin([j0], None)
    b.animation("spin", [(j0, "rotation", "LINEAR", np.array([0.0, 1.0]), axis_angle([0, 0, 1], [0, 1.0]))])
    scene, ch = _load(tmp_path, b)
    np.testing.assert_allclose(scene.nodes[group].matrix, rest, atol=1e-6)
    d = sample_deltas(ch, scene.clips[0], np.array([0.5]))[0, 0]
    local = compose_trs(np.array([0.0, 1, 0]), axis_angle([0, 0, 1], 0.5), np.ones(3))
    # no inverseBindMatrices: IBM = identity, so the vertex moves by G alone
    v = ch.meshes[0].primitives[0].positions[0]  # in the scene frame chosen by the rig
    want = (rest @ local @ np.array([0.5, 0.0, 0.0, 1.0]))[:3]
    np.testing.assert_allclose(d[:3, :3] @ v + d[:3, 3], want, atol=10 * F32)
    # the scene frame is the root bone at rest, so the root's rest delta is the identity
    from bonevat.sample import rest_deltas

    np.testing.assert_allclose(rest_deltas(ch)[0], np.eye(4), atol=10 * F32)


def test_frame_grid_spans_the_clip_evenly():
    from bonevat.model import Clip

    clip = Clip("c", [], 0.5, 1.5)
    g = frame_grid(clip, 30)
    assert g.count == 31 and g.rate == 30
    np.testing.assert_allclose(g.times[[0, -1]], [0.5, 1.5])
    clip = Clip("c", [], 0.0, 0.958)
    g = frame_grid(clip, 30)
    assert g.count == 30  # round(28.74) + 1
    assert g.rate == pytest.approx(29 / 0.958)
    assert frame_grid(Clip("still", [], 2.0, 2.0), 30).count == 1
