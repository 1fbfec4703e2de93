"""Write the regression mutants of tests/fuzz_cases/: one small file per class of bad input that
once escaped bonevat's bad-input contract, built from the synthetic rigs of tests/rigs.py.

    python tests/fuzz_cases/make_cases.py        # rewrites the files and cases.json

Each case must bake or fail cleanly (tests/test_fuzz_cases.py runs them in a folder laid out like
the fuzzer's: the case in src/, a canary file in outside/). URIs that escape the source folder name
../outside/canary.bin or system files; a case never depends on where the repository lives.
"""

from __future__ import annotations

import base64
import copy
import json
import math
import struct
import sys
from collections.abc import Callable
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from fuzz.mutate import CANARY_NAME, build_glb, dump_json, parse_glb  # noqa: E402
from rigs import chain_rig, strip_mesh  # noqa: E402

#: name → (what, expected status: "clean" (must be refused), "either", "baked"), filled by @case
CASES: dict[str, tuple[str, str, Callable]] = {}


def case(name: str, what: str, expect: str = "either"):
    def register(fn):
        CASES[name] = (what, expect, fn)
        return fn

    return register


def _rig(bones: int = 2, **kw):
    b, _ = chain_rig(bones, **kw)
    doc, blob = parse_glb(b.glb())
    return doc, bytearray(blob)


def _floats(doc, blob, accessor: int) -> list[int]:
    """BIN offsets of every float of ``accessor`` (tightly packed, as GltfBuilder writes them)."""
    acc = doc["accessors"][accessor]
    bv = doc["bufferViews"][acc["bufferView"]]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc["type"]]
    start = bv.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return [start + 4 * i for i in range(acc["count"] * width)]


def _set(blob, offsets, value) -> None:
    for o in offsets:
        struct.pack_into("<f", blob, o, value)


def _glb(doc, blob, infinity="overflow") -> tuple[str, bytes]:
    return "glb", build_glb(doc, bytes(blob), infinity)


def _gltf(doc, blob, uri: str | None = None, infinity="overflow") -> tuple[str, bytes]:
    """A .gltf with the BIN as a data URI (or, given ``uri``, pointing buffer 0 there)."""
    doc = copy.deepcopy(doc)
    doc["buffers"][0]["uri"] = (
        uri or "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    )
    return "gltf", dump_json(doc, infinity, indent=1).encode()


def _ibm(doc) -> int:
    return doc["skins"][0]["inverseBindMatrices"]


def _times(doc) -> int:
    return doc["animations"][0]["samplers"][0]["input"]


def _with_image(doc, uri: str) -> dict:
    doc = copy.deepcopy(doc)
    doc["images"] = [{"uri": uri, "mimeType": "image/png"}]
    doc["textures"] = [{"source": 0}]
    doc["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    doc["meshes"][0]["primitives"][0]["material"] = 0
    return doc


# --- inverse bind matrices and node transforms -----------------------------------------------------


@case("nan-inverse-bind-matrix", "a NaN in skin 0's inverse bind matrices", "clean")
def _():
    doc, blob = _rig()
    _set(blob, _floats(doc, blob, _ibm(doc))[:1], math.nan)
    return _glb(doc, blob)


@case("singular-inverse-bind-matrix", "an all-zero (singular) inverse bind matrix (LinAlgError in rig.py)")
def _():
    doc, blob = _rig()
    _set(blob, _floats(doc, blob, _ibm(doc))[16:32], 0.0)
    return _glb(doc, blob)


@case("inf-node-matrix", "a joint's matrix holds infinity (written as 1e999)", "clean")
def _():
    doc, blob = _rig()
    doc["nodes"][1].pop("translation", None)
    doc["nodes"][1]["matrix"] = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, math.inf, 0, 0, 1]
    return _glb(doc, blob)


@case("singular-node-matrix", "a joint's matrix is singular (a repeated row)")
def _():
    doc, blob = _rig()
    doc["nodes"][1].pop("translation", None)
    doc["nodes"][1]["matrix"] = [1, 1, 0, 0, 1, 1, 0, 0, 0, 0, 1, 0, 0, 1, 0, 1]
    return _glb(doc, blob)


@case("non-affine-node-matrix", "a joint's matrix has a projective last row")
def _():
    doc, blob = _rig()
    doc["nodes"][1].pop("translation", None)
    doc["nodes"][1]["matrix"] = [1, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0, 0, 1, 0, 1]
    return _glb(doc, blob)


@case("zero-scale-joint", "a joint scaled by 0 (its global matrix is singular)")
def _():
    doc, blob = _rig()
    doc["nodes"][0]["scale"] = [0, 0, 0]
    return _glb(doc, blob)


@case("zero-quaternion", "a joint's rotation is the zero quaternion")
def _():
    doc, blob = _rig()
    doc["nodes"][1]["rotation"] = [0, 0, 0, 0]
    return _glb(doc, blob)


@case("huge-translation", "a joint translated by 1e308")
def _():
    doc, blob = _rig()
    doc["nodes"][0]["translation"] = [1e308, 0, 0]
    return _glb(doc, blob)


# --- hierarchy and skins ----------------------------------------------------------------------------


@case("node-cycle", "node 0 is a child of its own child", "clean")
def _():
    doc, blob = _rig()
    doc["nodes"][1]["children"] = [0]
    return _glb(doc, blob)


@case("node-two-parents", "a node listed as the child of two nodes", "clean")
def _():
    doc, blob = _rig(3)
    doc["nodes"][0]["children"].append(2)
    return _glb(doc, blob)


@case("duplicate-joints", "skin 0 lists one node twice")
def _():
    doc, blob = _rig(3)
    doc["skins"][0]["joints"][2] = doc["skins"][0]["joints"][0]
    return _glb(doc, blob)


@case("joint-out-of-range", "skin 0 names node 99 of 3", "clean")
def _():
    doc, blob = _rig()
    doc["skins"][0]["joints"][1] = 99
    return _glb(doc, blob)


@case("vertex-joint-index-out-of-range", "JOINTS_0 names joint 200 of a 2-joint skin", "clean")
def _():
    doc, blob = _rig()
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["JOINTS_0"]]
    struct.pack_into("<H", blob, doc["bufferViews"][acc["bufferView"]]["byteOffset"], 200)
    return _glb(doc, blob)


@case("negative-weights", "WEIGHTS_0 holds a negative weight")
def _():
    doc, blob = _rig()
    w = doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]
    _set(blob, _floats(doc, blob, w)[:1], -0.5)
    return _glb(doc, blob)


# --- accessors, views, buffers ----------------------------------------------------------------------


@case("huge-count-no-buffer-view", "POSITION: count 1e12 and no bufferView (all zeros)", "clean")
def _():
    doc, blob = _rig()
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    acc.pop("bufferView")
    acc["count"] = 10**12
    return _glb(doc, blob)


@case("count-1e8-key-times", "key times: count 1e8 and no bufferView")
def _():
    doc, blob = _rig()
    acc = doc["accessors"][_times(doc)]
    acc.pop("bufferView")
    acc["count"] = 10**8
    return _glb(doc, blob)


@case("misaligned-stride", "a float accessor's bufferView has byteStride 3", "clean")
def _():
    doc, blob = _rig()
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    doc["bufferViews"][acc["bufferView"]]["byteStride"] = 3
    return _glb(doc, blob)


@case("buffer-view-beyond-buffer", "a bufferView 2^40 bytes long", "clean")
def _():
    doc, blob = _rig()
    doc["bufferViews"][0]["byteLength"] = 2**40
    return _glb(doc, blob)


@case("component-type-double", "componentType 5130 (double) and type VEC5", "clean")
def _():
    doc, blob = _rig()
    doc["accessors"][0]["componentType"] = 5130
    doc["accessors"][1]["type"] = "VEC5"
    return _glb(doc, blob)


@case("byte-offset-none", "buffer view 0's byteOffset is null (read as absent)", "either")
def _():
    doc, blob = _rig()
    doc["bufferViews"][0]["byteOffset"] = None
    return _glb(doc, blob)


@case("index-as-string", "an accessor's bufferView is the string '0'", "clean")
def _():
    doc, blob = _rig()
    doc["accessors"][0]["bufferView"] = "0"
    return _glb(doc, blob)


@case("sampler-input-null", "an animation sampler's input is null", "clean")
def _():
    doc, blob = _rig()
    doc["animations"][0]["samplers"][0]["input"] = None
    return _glb(doc, blob)


@case("channel-without-target", "an animation channel has no target", "clean")
def _():
    doc, blob = _rig()
    del doc["animations"][0]["channels"][0]["target"]
    return _glb(doc, blob)


@case("cubicspline-wrong-count", "CUBICSPLINE interpolation over LINEAR's value count", "clean")
def _():
    doc, blob = _rig()
    doc["animations"][0]["samplers"][0]["interpolation"] = "CUBICSPLINE"
    return _glb(doc, blob)


# --- key times --------------------------------------------------------------------------------------


@case("last-key-1e4-seconds", "the last keyframe at 10,000 s (300,001 frames at 30 fps)")
def _():
    doc, blob = _rig()
    _set(blob, _floats(doc, blob, _times(doc))[-1:], 1e4)
    return _glb(doc, blob)


@case("first-key-minus-1e9-seconds", "the first keyframe at -1e9 s (frame_grid allocation)")
def _():
    doc, blob = _rig()
    _set(blob, _floats(doc, blob, _times(doc))[:1], -1e9)
    return _glb(doc, blob)


@case("key-time-nan", "a NaN keyframe time", "clean")
def _():
    doc, blob = _rig()
    _set(blob, _floats(doc, blob, _times(doc))[-1:], math.nan)
    return _glb(doc, blob)


@case("key-times-decreasing", "keyframe times that decrease", "clean")
def _():
    doc, blob = _rig()
    offs = _floats(doc, blob, _times(doc))
    _set(blob, offs[:1], 5.0)
    return _glb(doc, blob)


# --- names ------------------------------------------------------------------------------------------


@case("name-with-newline-error", "a mesh named 'strip\\nInjected' whose joint index is out of range", "clean")
def _():
    b, _ = chain_rig(2)
    b.doc["meshes"][0]["name"] = "strip\nInjected line"
    bad = b.mesh("bad\nline", [strip_mesh(b, [[9, 0, 0, 0]], [[1, 0, 0, 0]])])
    b.node("bad", mesh=bad, skin=0)
    doc, blob = parse_glb(b.glb())
    return _glb(doc, blob)


@case("name-with-newline-warning", "a mesh named with a newline and weights summing to 0.9 (a warning)")
def _():
    doc, blob = _rig()
    doc["meshes"][0]["name"] = "strip\nwarning: injected"
    w = doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]
    offs = _floats(doc, blob, w)
    _set(blob, offs[::4], 0.9)
    return _glb(doc, blob)


@case("name-with-control-characters", "an animation named with an escape sequence and a NUL, no channels")
def _():
    doc, blob = _rig()
    doc["animations"][0]["name"] = "\x1b[31mred\x00"
    doc["skins"][0]["joints"][1] = 50
    return _glb(doc, blob)


# --- extensions -------------------------------------------------------------------------------------


@case("draco-required", "extensionsRequired: KHR_draco_mesh_compression", "clean")
def _():
    doc, blob = _rig()
    doc["extensionsRequired"] = doc["extensionsUsed"] = ["KHR_draco_mesh_compression"]
    return _glb(doc, blob)


@case("unknown-extension-required", "extensionsRequired names an unknown extension and a number", "clean")
def _():
    doc, blob = _rig()
    doc["extensionsRequired"] = ["EXT_unknown_thing", 5]
    return _glb(doc, blob)


# --- URIs -------------------------------------------------------------------------------------------


@case("image-uri-parent", f"an image URI ../outside/{CANARY_NAME}", "clean")
def _():
    doc, blob = _rig()
    return _gltf(_with_image(doc, f"../outside/{CANARY_NAME}"), blob)


@case("image-uri-percent-encoded", f"an image URI %2e%2e/outside/{CANARY_NAME}", "clean")
def _():
    doc, blob = _rig()
    return _gltf(_with_image(doc, f"%2e%2e%2Foutside%2F{CANARY_NAME}"), blob)


@case("image-uri-directory", "an image URI naming the source folder itself ('.')", "clean")
def _():
    doc, blob = _rig()
    return _gltf(_with_image(doc, "."), blob)


@case("buffer-uri-etc-passwd", "buffer 0 at ../../../../../../../../etc/passwd", "clean")
def _():
    doc, blob = _rig()
    return _gltf(doc, blob, "../../../../../../../../etc/passwd")


@case("buffer-uri-absolute", "buffer 0 at /etc/passwd", "clean")
def _():
    doc, blob = _rig()
    return _gltf(doc, blob, "/etc/passwd")


@case("buffer-uri-dev-zero", "buffer 0 at /dev/zero (an endless read)", "clean")
def _():
    doc, blob = _rig()
    return _gltf(doc, blob, "/dev/zero")


@case("buffer-uri-proc-environ", "buffer 0 at /proc/self/environ", "clean")
def _():
    doc, blob = _rig()
    return _gltf(doc, blob, "/proc/self/environ")


@case("buffer-data-uri-malformed", "buffer 0's data URI is not base64", "clean")
def _():
    doc, blob = _rig()
    return _gltf(doc, blob, "data:application/octet-stream;base64,@@@@")


@case("glb-buffer-uri-parent", "a GLB whose buffer 0 names ../outside/canary.bin", "clean")
def _():
    doc, blob = _rig()
    doc["buffers"][0]["uri"] = f"../outside/{CANARY_NAME}"
    return _glb(doc, blob)


# --- the container ----------------------------------------------------------------------------------


@case("glb-truncated", "a GLB cut inside its BIN chunk", "clean")
def _():
    doc, blob = _rig()
    data = build_glb(doc, bytes(blob))
    return "glb", data[: len(data) - 40]


@case("glb-chunk-length-huge", "the JSON chunk declares 2^32-8 bytes", "clean")
def _():
    doc, blob = _rig()
    data = bytearray(build_glb(doc, bytes(blob)))
    struct.pack_into("<I", data, 12, 2**32 - 8)
    return "glb", bytes(data)


@case("gltf-deeply-nested", "extras nested 5,000 arrays deep (RecursionError in json)", "clean")
def _():
    doc, blob = _rig()
    text = _gltf(doc, blob)[1]
    return "gltf", text.replace(b"{", b'{"extras":' + b"[" * 5000 + b"]" * 5000 + b",", 1)


@case("gltf-nan-token", "a NaN token in the JSON (not JSON)", "clean")
def _():
    doc, blob = _rig()
    doc["nodes"][0]["translation"] = [math.nan, 0, 0]
    return _gltf(doc, blob, infinity="token")


@case("sampler-null", "a channel's sampler is null (TypeError in the schema's sampler check)", "clean")
def _():
    doc, blob = _rig()
    doc["animations"][0]["channels"][0]["sampler"] = None
    return _glb(doc, blob)


@case("signalling-nan-weights", "a signalling NaN in the weights (RuntimeWarning in the float cast)", "clean")
def _():
    doc, blob = _rig()
    weights = doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]
    struct.pack_into("<I", blob, _floats(doc, blob, weights)[0], 0x7F800001)
    return _glb(doc, blob)


@case("buffer-byte-length-1e12", "an external buffer declares 1e12 bytes (MemoryError reading it)", "clean")
def _():
    doc, blob = _rig()
    doc["buffers"][0]["byteLength"] = 10**12
    return _gltf(doc, blob, uri="buffer-byte-length-1e12.gltf")  # a file that exists: the case itself


@case("buffer-byte-length-null", "a buffer's byteLength is null (TypeError comparing sizes)", "clean")
def _():
    doc, blob = _rig()
    doc["buffers"][0]["byteLength"] = None
    return _glb(doc, blob)


@case("buffer-uri-dot", "buffer URI '.' names the source's folder (IndexError on its path parts)", "clean")
def _():
    doc, blob = _rig()
    return _gltf(doc, blob, uri=".")


@case("accessor-max-wrong-type", "accessor max holds a list, not a number (pygltflib TypeError)", "clean")
def _():
    doc, blob = _rig()
    doc["accessors"][0]["max"] = [[None], 1, 0]
    return _glb(doc, blob)


@case("accessors-not-an-array", "accessors is a number (TypeError taking its length)", "clean")
def _():
    doc, blob = _rig()
    doc["accessors"] = 1e308
    return _glb(doc, blob)


@case("long-name-bad-joint", "a 12,000-character mesh name in an error line", "clean")
def _():
    doc, blob = _rig()
    doc["meshes"][0]["name"] = "x" * 12000
    joints = doc["meshes"][0]["primitives"][0]["attributes"]["JOINTS_0"]
    acc = doc["accessors"][joints]
    start = doc["bufferViews"][acc["bufferView"]].get("byteOffset", 0) + acc.get("byteOffset", 0)
    struct.pack_into("<H", blob, start, 127)  # a joint past the skin's 2
    return _glb(doc, blob)


@case("attributes-empty", "a primitive's attributes are {} (AttributeError reading POSITION)", "clean")
def _():
    doc, blob = _rig()
    doc["meshes"][0]["primitives"][0]["attributes"] = {}
    return _glb(doc, blob)


def main() -> None:
    for old in HERE.glob("*.gl*"):
        old.unlink()
    manifest = {}
    for name, (what, expect, fn) in CASES.items():
        kind, data = fn()
        file = f"{name}.{kind}"
        (HERE / file).write_bytes(data)
        manifest[name] = {"file": file, "what": what, "expect": expect}
    (HERE / "cases.json").write_text(json.dumps(manifest, indent=1) + "\n")
    total = sum((HERE / m["file"]).stat().st_size for m in manifest.values())
    print(f"wrote {len(manifest)} cases, {total:,} bytes, into {HERE}")


if __name__ == "__main__":
    main()
