"""The glTF reader on synthetic files: accessors, containers, animation outputs."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ASSET_NAMES, asset
from rigs import axis_angle, chain_rig, strip_mesh

from bonevat.errors import InputError
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.io.gltf_reader import read_gltf


def _write(tmp_path, b: GltfBuilder, name="rig.glb"):
    p = tmp_path / name
    p.write_bytes(b.glb())
    return p


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_assets_read(name):
    scene = read_gltf(asset(name))
    assert scene.skins and scene.clips
    for clip in scene.clips:
        assert clip.end >= clip.start
        for ch in clip.channels:
            assert np.all(np.diff(ch.times) > 0)


def test_normalized_integer_rotations_and_weights(tmp_path):
    b, nodes = chain_rig(2, clip=False)
    q = axis_angle([0, 0, 1], [0.0, 1.0])
    b.animation(
        "n",
        [(nodes[1], "rotation", "LINEAR", np.array([0.0, 1.0]), np.rint(q * 32767))],
        output_dtype=np.int16,
        normalized=True,
    )
    scene = read_gltf(_write(tmp_path, b))
    got = scene.clips[0].channels[0].values
    np.testing.assert_allclose(got, np.rint(q * 32767) / 32767, atol=0)
    # -32768 clamps to -1 per the spec
    b, nodes = chain_rig(1, clip=False)
    keys = np.array([[0, 0, 0, -32768], [0, 0, 0, 32767]])
    b.animation(
        "c",
        [(nodes[0], "rotation", "STEP", np.array([0.0, 1.0]), keys)],
        output_dtype=np.int16,
        normalized=True,
    )
    got = read_gltf(_write(tmp_path, b, "clamp.glb")).clips[0].channels[0].values
    np.testing.assert_array_equal(got[:, 3], [-1.0, 1.0])


def test_ubyte_normalized_weights_and_eight_influences(tmp_path):
    b = GltfBuilder()
    nodes = [b.node(f"j{i}", translation=[i, 0, 0]) for i in range(8)]
    joints = np.array([[0, 1, 2, 3, 4, 5, 6, 7]])
    w = np.array([[60, 50, 40, 30, 25, 20, 15, 15]])  # sums to 255
    attrs = {
        "POSITION": b.accessor(np.zeros((1, 3)), bounds=True),
        "JOINTS_0": b.accessor(joints[:, :4], np.uint8),
        "WEIGHTS_0": b.accessor(w[:, :4], np.uint8, normalized=True),
        "JOINTS_1": b.accessor(joints[:, 4:], np.uint8),
        "WEIGHTS_1": b.accessor(w[:, 4:], np.uint8, normalized=True),
    }
    b.node("m", mesh=b.mesh("m", [{"attributes": attrs}]), skin=0)
    b.skin(nodes, np.repeat(np.eye(4)[None], 8, 0))
    b.animation("a", [(nodes[0], "translation", "LINEAR", np.array([0.0, 1.0]), np.zeros((2, 3)))])
    prim = read_gltf(_write(tmp_path, b)).meshes[0].primitives[0]
    np.testing.assert_array_equal(prim.joints, joints)
    np.testing.assert_allclose(prim.weights, w / 255.0)


def test_sparse_accessor_replaces_elements(tmp_path):
    b = GltfBuilder()
    base = np.arange(12, dtype=float).reshape(4, 3)
    acc = b.accessor(base, sparse={"indices": [1, 3], "values": [[9, 9, 9], [7, 7, 7]]})
    zero = b.accessor(None, sparse={"indices": [2], "values": [[1, 2, 3]]}, count=4)
    b.doc["meshes"] = [{"primitives": [{"attributes": {"POSITION": acc, "NORMAL": zero}}]}]
    b.node("m", mesh=0)
    scene = read_gltf(_write(tmp_path, b))
    prim = scene.meshes[0].primitives[0]
    np.testing.assert_array_equal(prim.positions, [[0, 1, 2], [9, 9, 9], [6, 7, 8], [7, 7, 7]])
    np.testing.assert_array_equal(prim.normals, [[0, 0, 0], [0, 0, 0], [1, 2, 3], [0, 0, 0]])


def test_gltf_with_data_uri_and_with_external_buffer(tmp_path):
    b, _ = chain_rig(3)
    glb = read_gltf(_write(tmp_path, b))
    text, _ = b.gltf()
    (tmp_path / "embedded.gltf").write_text(text)
    text, blob = b.gltf(external="rig data.bin")
    (tmp_path / "external.gltf").write_text(text)
    (tmp_path / "rig data.bin").write_bytes(blob)
    for name in ("embedded.gltf", "external.gltf"):
        other = read_gltf(tmp_path / name)
        np.testing.assert_array_equal(
            other.meshes[0].primitives[0].positions, glb.meshes[0].primitives[0].positions
        )
        np.testing.assert_array_equal(other.skins[0].inverse_binds, glb.skins[0].inverse_binds)


def test_several_primitives_and_missing_inverse_binds(tmp_path):
    b = GltfBuilder()
    j = b.node("j", translation=[0, 1, 0])
    prims = [strip_mesh(b, [[0, 0, 0, 0]] * 3, [[1, 0, 0, 0]] * 3) for _ in range(2)]
    b.node("m", mesh=b.mesh("m", prims), skin=0)
    b.skin([j], None)
    scene = read_gltf(_write(tmp_path, b))
    assert len(scene.meshes[0].primitives) == 2
    np.testing.assert_array_equal(scene.skins[0].inverse_binds, np.eye(4)[None])


def test_cubicspline_output_is_split_per_key(tmp_path):
    b, nodes = chain_rig(1, clip=False)
    v = np.arange(2 * 3 * 3, dtype=float).reshape(6, 3)
    b.animation("c", [(nodes[0], "translation", "CUBICSPLINE", np.array([0.0, 1.0]), v)])
    ch = read_gltf(_write(tmp_path, b)).clips[0].channels[0]
    assert ch.values.shape == (2, 3, 3)
    np.testing.assert_array_equal(ch.values[1, 1], v[4])


def test_draco_is_refused_with_the_fix(tmp_path):
    b, _ = chain_rig(1)
    b.doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    b.doc["extensionsUsed"] = ["KHR_draco_mesh_compression"]
    with pytest.raises(InputError, match=r"KHR_draco_mesh_compression.*gltf-transform"):
        read_gltf(_write(tmp_path, b))
