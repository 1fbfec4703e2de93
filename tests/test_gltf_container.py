"""The container and the checks before use: nothing outside the source's folder is ever read, the
JSON is checked against the schema, and every value the bake uses is checked before it is used."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from rigs import chain_rig

from bonevat.bake import bake
from bonevat.errors import InputError
from bonevat.io.gltf_reader import read_gltf
from bonevat.output import write_bake

CANARY = b"bonevat-canary-7f3a9c"


@pytest.fixture
def folder(tmp_path):
    """A source folder inside tmp_path, with a secret file beside it (outside it)."""
    (tmp_path / "secret.bin").write_bytes(CANARY * 64)
    src = tmp_path / "src"
    (src / "sub").mkdir(parents=True)
    return src


def _external(folder, uri: str, blob_name: str | None = None):
    """The chain rig as .gltf whose buffer has ``uri``; the real bytes at ``blob_name``."""
    b, _ = chain_rig(3)
    text, blob = b.gltf(external="placeholder.bin")
    doc = json.loads(text)
    doc["buffers"][0]["uri"] = uri
    if blob_name:
        (folder / blob_name).write_bytes(blob)
    path = folder / "rig.gltf"
    path.write_text(json.dumps(doc))
    return path


ESCAPES = [
    "../secret.bin",
    "sub/../../secret.bin",
    "%2e%2e/secret.bin",
    "%2E%2E%2Fsecret.bin",
    "..%5Csecret.bin",
    "/etc/passwd",
    "/dev/zero",
    "/proc/self/environ",
    "file:///etc/passwd",
    "http://example.com/x.bin",
    "C:/Windows/win.ini",
]


@pytest.mark.parametrize("uri", ESCAPES)
def test_buffer_uris_never_leave_the_source_folder(folder, uri):
    path = _external(folder, uri)
    with pytest.raises(InputError, match=r"outside the source's folder|only data: and relative"):
        read_gltf(path)


@pytest.mark.parametrize("uri", ESCAPES)
def test_image_uris_never_leave_the_source_folder(folder, tmp_path, uri):
    b, _ = chain_rig(3)
    b.doc["images"] = [{"uri": uri}]
    path = folder / "rig.glb"
    path.write_bytes(b.glb())
    with pytest.raises(InputError, match=r"image 0 .*(outside the source's folder|only data: and relative)"):
        bake(path)


def test_a_symbolic_link_out_of_the_folder_is_refused(folder, tmp_path):
    os.symlink(tmp_path / "secret.bin", folder / "link.bin")
    with pytest.raises(InputError, match="links to a file outside"):
        read_gltf(_external(folder, "link.bin"))


def test_a_directory_or_a_missing_file_is_refused(folder):
    with pytest.raises(InputError, match="not a regular file"):
        read_gltf(_external(folder, "sub"))
    with pytest.raises(InputError, match="does not exist"):
        read_gltf(_external(folder, "nope.bin"))


def test_a_relative_uri_inside_the_folder_is_read_and_an_image_carried(folder, tmp_path):
    path = _external(folder, "sub/rig%20data.bin", "sub/rig data.bin")
    assert len(read_gltf(path).meshes[0].primitives[0].positions) == 3
    doc = json.loads(path.read_text())
    doc["images"] = [{"uri": "sub/skin.png", "mimeType": "image/png"}]
    (folder / "sub" / "skin.png").write_bytes(b"\x89PNG fake image bytes")
    path.write_text(json.dumps(doc))
    out = write_bake(bake(path), tmp_path / "out")
    glb = (out / "rig.glb").read_bytes()
    assert b"\x89PNG fake image bytes" in glb and CANARY not in glb


def _glb(tmp_path, b, name="rig.glb"):
    path = tmp_path / name
    path.write_bytes(b.glb())
    return path


def _rig_with(tmp_path, change):
    b, nodes = chain_rig(3)
    change(b, nodes)
    return _glb(tmp_path, b)


def _ibm(value):
    def change(b, nodes):
        m = np.eye(4)[None].repeat(3, 0)
        m[1] = value
        b.doc["skins"][0]["inverseBindMatrices"] = b.accessor(m, mat4=True)

    return change


def _set(path: tuple, value):
    def change(b, nodes):
        obj = b.doc
        for key in path[:-1]:
            obj = obj[key]
        obj[path[-1]] = value

    return change


def _key_times(times):
    def change(b, nodes):
        b.doc["animations"] = []
        q = [[0, 0, 0, 1]] * len(times)
        b.animation("long", [(nodes[0], "rotation", "LINEAR", np.array(times), q)])

    return change


def _singular(b, nodes):
    b.doc["nodes"][nodes[1]]["scale"] = [0, 0, 0]


NON_AFFINE = np.eye(4)
NON_AFFINE[3, 1] = 0.5  # a projective last row

BAD = {
    "nan-ibm": (_ibm(np.full((4, 4), np.nan)), r"skin 0 'skin' inverseBindMatrices: accessor \d+ holds NaN"),
    "singular-ibm": (_ibm(np.diag([1.0, 0.0, 1.0, 1.0])), "inverse bind matrix 1 is singular"),
    "non-affine-ibm": (_ibm(NON_AFFINE), "not affine"),
    "string-count": (_set(("accessors", 0, "count"), "3"), r"accessors\[0\]\.count is '3'"),
    "float-index": (_set(("nodes", 0, "mesh"), 0.5), r"nodes\[0\]\.mesh is 0\.5"),
    "index-range": (_set(("skins", 0, "joints"), [0, 1, 99]), r"skins\[0\]\.joints\[2\] is 99, not an index"),
    "duplicate-joint": (_set(("skins", 0, "joints"), [0, 1, 1]), "lists an element twice"),
    "two-parents": (_set(("nodes", 2, "children"), [1]), "already has a parent"),
    "inf-matrix": (_set(("nodes", 0, "matrix"), [1e400] + [0] * 15), "Infinity is not JSON"),
    "huge-scale": (_set(("nodes", 0, "scale"), [1e308, 1, 1]), r"beyond ±1e\+30"),
    "zero-quaternion": (_set(("nodes", 0, "rotation"), [0, 0, 0, 0]), "not a unit quaternion"),
    "unknown-required": (_set(("extensionsRequired",), ["EXT_who"]), "EXT_who, which bonevat does not know"),
    "long-clip": (_key_times([0.0, 1e4]), r"300,000 frames at 30 fps, more than the 18,000 allowed"),
    "early-clip": (_key_times([-1e9, 0.0]), "frames at 30 fps, more than"),
    "newline-name": (_set(("skins", 0, "joints"), [0, 1, "x\ny"]), r"is 'x\\ny'"),
    # properties the schema does not declare, in objects the reader takes straight from the JSON
    "node-extras-string": (_set(("nodes", 0, "extras"), "x"), "a property has the wrong type"),
    "accessor-extensions-list": (_set(("accessors", 0, "extensions"), [1]), "a property has the wrong type"),
    "channel-extras-number": (_set(("animations", 0, "channels", 0, "extras"), 3), "has the wrong type"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_values_are_refused_before_use(tmp_path, case):
    change, pattern = BAD[case]
    path = _rig_with(tmp_path, change)
    with pytest.raises(InputError, match=pattern) as caught:
        bake(path)
    assert "\n" not in str(caught.value)


def test_a_number_too_large_for_float64_is_not_finite(folder):
    path = _external(folder, "rig.bin", "rig.bin")
    doc = json.loads(path.read_text())
    doc["nodes"][0]["translation"] = [12345.5, 0, 0]
    path.write_text(json.dumps(doc).replace("12345.5", "1e400"))
    with pytest.raises(InputError, match=r"nodes\[0\]\.translation\[0\] is inf, not a finite number"):
        read_gltf(path)


def test_a_huge_accessor_without_a_buffer_view_is_refused_before_allocating(tmp_path):
    def change(b, nodes):
        b.doc["accessors"].append({"componentType": 5126, "type": "VEC3", "count": 10**11})
        b.doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = len(b.doc["accessors"]) - 1

    with pytest.raises(InputError, match="with no buffer view, more than the"):
        bake(_rig_with(tmp_path, change))


def test_float_joints_negative_weights_and_indices_past_the_vertices(tmp_path):
    def float_joints(b, nodes):
        a = b.doc["meshes"][0]["primitives"][0]["attributes"]
        a["JOINTS_0"] = b.accessor(np.zeros((3, 4)))

    def negative(b, nodes):
        a = b.doc["meshes"][0]["primitives"][0]["attributes"]
        a["WEIGHTS_0"] = b.accessor(np.array([[1.5, -0.5, 0, 0]] * 3))

    def indices(b, nodes):
        b.doc["meshes"][0]["primitives"][0]["indices"] = b.accessor(np.array([0, 1, 7]), np.uint16)

    for change, pattern in [
        (float_joints, "holds float values where integers belong"),
        (negative, "negative weights"),
        (indices, "indices reach vertex 7 of 3"),
    ]:
        with pytest.raises(InputError, match=pattern):
            bake(_rig_with(tmp_path, change))


def test_a_singular_rest_transform_above_a_rigid_mesh(tmp_path):
    def change(b, nodes):
        b.doc["nodes"][nodes[1]]["scale"] = [0, 0, 0]
        m = b.doc["nodes"][-1]["mesh"]
        b.node("prop", nodes[1], mesh=m)

    with pytest.raises(InputError, match="singular rest transform"):
        bake(_rig_with(tmp_path, change))


def test_quantized_positions_are_read(tmp_path):
    """KHR_mesh_quantization: int16 positions, as gltfpack writes them."""

    def change(b, nodes):
        b.doc["extensionsUsed"] = b.doc["extensionsRequired"] = ["KHR_mesh_quantization"]
        a = b.doc["meshes"][0]["primitives"][0]["attributes"]
        a["POSITION"] = b.accessor(np.array([[0, 0, 0], [0, 1, 0], [0, 2, 0]], np.int16))

    scene = read_gltf(_rig_with(tmp_path, change))
    np.testing.assert_array_equal(scene.meshes[0].primitives[0].positions, [[0, 0, 0], [0, 1, 0], [0, 2, 0]])


def test_texture_transform_travels_with_the_material(tmp_path):
    """KHR_texture_transform (required by the source) is carried into the output GLB, still required."""

    def change(b, nodes):
        b.doc["images"] = [{"uri": "data:image/png;base64,iVBORw0KGgo=", "mimeType": "image/png"}]
        b.doc["textures"] = [{"source": 0}]
        transform = {"KHR_texture_transform": {"scale": [2, 2], "offset": [0.5, 0]}}
        b.doc["materials"] = [
            {"pbrMetallicRoughness": {"baseColorTexture": {"index": 0, "extensions": transform}}}
        ]
        b.doc["meshes"][0]["primitives"][0]["material"] = 0
        b.doc["extensionsUsed"] = b.doc["extensionsRequired"] = ["KHR_texture_transform"]

    out = write_bake(bake(_rig_with(tmp_path, change)), tmp_path / "out")
    raw = (out / "rig.glb").read_bytes()
    doc = json.loads(raw[20 : 20 + int.from_bytes(raw[12:16], "little")])
    info = doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]
    assert info["extensions"]["KHR_texture_transform"] == {"scale": [2, 2], "offset": [0.5, 0]}
    assert doc["extensionsRequired"] == doc["extensionsUsed"] == ["KHR_texture_transform"]
