"""Gathering the skeleton and the meshes bound to it."""

from __future__ import annotations

import numpy as np
import pytest
from rigs import axis_angle, chain_rig, strip_mesh

from bonevat.anim.pose import world_matrices
from bonevat.bake import BakeOptions, bake
from bonevat.errors import InputError
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.io.gltf_reader import read_gltf
from bonevat.rig import build_character
from bonevat.sample import sample_deltas


def _path(tmp_path, b, name="rig.glb"):
    p = tmp_path / name
    p.write_bytes(b.glb())
    return p


def _prop(b: GltfBuilder, parent: int, name: str, **fields) -> int:
    mesh = b.mesh(
        name,
        [{"attributes": {"POSITION": b.accessor(np.array([[0.2, 0.0, 0.0], [0.0, 0.3, 0.0]]), bounds=True)}}],
    )
    return b.node(name, parent, mesh=mesh, **fields)


def test_rigid_mesh_follows_its_joint_exactly(tmp_path):
    b, nodes = chain_rig(3)
    holder = b.node("holder", nodes[2], translation=[0.5, 0, 0], rotation=axis_angle([0, 1, 0], 0.4))
    prop = _prop(b, holder, "prop", scale=[2, 2, 2])
    scene = read_gltf(_path(tmp_path, b))
    ch = build_character(scene)
    assert ch.skeleton.count == 3  # the static chain holder → prop adds no bone
    part = next(m for m in ch.meshes if m.name == "prop")
    assert part.rigid and np.all(part.primitives[0].bones == 2)
    t = np.array([0.0, 0.6, 1.0])
    d = sample_deltas(ch, scene.clips[0], t)[:, 2]
    world = world_matrices(scene, scene.clips[0], t)[:, prop]
    src = scene.meshes[scene.nodes[prop].mesh].primitives[0].positions
    bound = part.primitives[0].positions
    got = np.einsum("fij,vj->fvi", d[:, :3, :3], bound) + d[:, None, :3, 3]
    want = np.einsum("fij,vj->fvi", world[:, :3, :3], src) + world[:, None, :3, 3]
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_animated_node_between_joint_and_mesh_becomes_a_bone(tmp_path):
    b, nodes = chain_rig(2)
    lid = b.node("lid", nodes[1], translation=[0, 0.2, 0])
    _prop(b, lid, "lid_mesh")
    b.doc["animations"][0]["channels"].append({"sampler": 0, "target": {"node": lid, "path": "rotation"}})
    ch = build_character(read_gltf(_path(tmp_path, b)))
    # the mesh's own node becomes the bone: its world transform holds every animated ancestor
    assert ch.skeleton.names == ["j0", "j1", "lid_mesh"]
    assert ch.skeleton.parents.tolist() == [-1, 0, 1]


def test_skins_sharing_joints_share_bones(tmp_path):
    b, nodes = chain_rig(2)
    mesh = b.mesh("second", [strip_mesh(b, [[0, 0, 0, 0]], [[1, 0, 0, 0]])])
    b.node("second", mesh=mesh, skin=1)
    # the second skin lists the same joints in the other order, with the same inverse binds
    bind = np.repeat(np.eye(4)[None], 2, 0)
    bind[1, 1, 3] = 1.0
    b.skin(nodes[::-1], np.linalg.inv(bind)[::-1])
    ch = build_character(read_gltf(_path(tmp_path, b)))
    assert ch.skeleton.count == 2
    # joint 0 of skin 1 is node j1, which is bone 1
    assert ch.meshes[1].primitives[0].bones[0, 0] == 1


def test_skins_disagreeing_on_a_bind_pose_are_refused(tmp_path):
    b, nodes = chain_rig(2)
    mesh = b.mesh("second", [strip_mesh(b, [[0, 0, 0, 0]], [[1, 0, 0, 0]])])
    b.node("second", mesh=mesh, skin=1)
    b.skin(nodes, None)  # identity binds: differ from skin 0 for j1
    with pytest.raises(InputError, match="disagree on the bind pose of joint 'j1'"):
        build_character(read_gltf(_path(tmp_path, b)))


def test_unweighted_vertices_bind_to_the_root_with_a_count(tmp_path):
    b = GltfBuilder()
    j0 = b.node("j0")
    j1 = b.node("j1", j0, translation=[0, 1, 0])
    mesh = b.mesh("m", [strip_mesh(b, [[1, 0, 0, 0]] * 3, [[1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]])])
    b.node("m", mesh=mesh, skin=0)
    b.skin([j0, j1], None)
    b.animation("a", [(j1, "rotation", "LINEAR", np.array([0.0, 1.0]), axis_angle([0, 0, 1], [0, 1]))])
    ch = build_character(read_gltf(_path(tmp_path, b)))
    w = next(x for x in ch.warnings if x.code == "unweighted-vertices")
    assert w.amount == 2 and "2 vertices" in w.message
    assert ch.meshes[0].primitives[0].bones[1:, 0].tolist() == [0, 0]


def test_more_than_four_influences_warn_with_the_weight_lost(tmp_path):
    b = GltfBuilder()
    nodes = [b.node(f"j{i}", translation=[i, 0, 0]) for i in range(6)]
    joints = [[0, 1, 2, 3, 4, 5, 0, 0], [0, 1, 0, 0, 0, 0, 0, 0]]
    weights = [[0.3, 0.2, 0.2, 0.1, 0.12, 0.08, 0, 0], [0.5, 0.5, 0, 0, 0, 0, 0, 0]]
    b.node("m", mesh=b.mesh("m", [strip_mesh(b, joints, weights)]), skin=0)
    b.skin(nodes, None)
    b.animation("a", [(nodes[0], "translation", "LINEAR", np.array([0.0, 1.0]), [[0, 0, 0], [1, 0, 0]])])
    result = bake(_path(tmp_path, b), BakeOptions())
    w = next(x for x in result.warnings if x.code == "dropped-influences")
    # the fifth and sixth strongest, 0.1 and 0.08, are dropped from the first vertex
    assert w.amount == pytest.approx(0.18)
    assert "1 vertices" in w.message


def test_non_uniform_scale_warns_naming_the_bone_and_the_error(tmp_path):
    b, nodes = chain_rig(2)
    b.animation("squash", [(nodes[1], "scale", "LINEAR", np.array([0.0, 1.0]), [[1, 1, 1], [1, 0.5, 1]])])
    result = bake(_path(tmp_path, b), BakeOptions(clips=("squash",)))
    w = next(x for x in result.warnings if x.code == "transform-fit")
    assert w.details["bones"] == ["j1"]
    # the vertex of j1 sits 0.1 from the bone axis; scale (1, 0.5, 1) is fitted by s = 5/6,
    # so x shrinks by 1/6: 0.1/6 ≈ 0.0167
    assert w.amount == pytest.approx(0.1 / 6, rel=0.05)
