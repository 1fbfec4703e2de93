"""Structure-aware mutations of skinned glTF documents, deterministic from a seed.

A :class:`Mutant` is a glTF document (JSON dict + BIN bytes) with a list of mutations applied to it,
plus byte-level edits of the serialized file. It stays structured until :func:`materialize` writes it
into a folder laid out as::

    root/src/mutant.glb (or .gltf, plus any side files)   the source under test
    root/outside/canary.bin                               a file the source must never reach

URIs may name the canary through placeholders (``@CANARY_ABS@``) that :func:`materialize` fills in,
so a mutant can point at it by a relative escape, an absolute path or a percent-encoded path.
"""

from __future__ import annotations

import base64
import copy
import json
import math
import os
import random
import struct
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np

TESTS = Path(__file__).resolve().parents[1]
ASSETS = TESTS / "assets"
if str(TESTS) not in sys.path:  # tests/rigs.py builds the synthetic bases
    sys.path.insert(0, str(TESTS))

GLB_MAGIC = 0x46546C67
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
ENTRY_STEM = "mutant"
CANARY_NAME = "canary.bin"
#: Bytes planted in the canary file; no output may ever contain them.
CANARY_MARKER = b"BONEVAT-FUZZ-CANARY-7f3a9c1e5b2d4f60"
CANARY_ABS = "@CANARY_ABS@"
SRC_ABS = "@SRC_ABS@"


# --- GLB container -------------------------------------------------------------------------------


class NotGlb(ValueError):
    """Bytes that are not a well-formed GLB."""


def parse_glb(data: bytes) -> tuple[dict, bytes]:
    """GLB bytes → (JSON document, BIN chunk bytes; b"" when there is none)."""
    if len(data) < 20:
        raise NotGlb("shorter than a GLB header")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != GLB_MAGIC or version != 2:
        raise NotGlb("bad magic or version")
    doc, blob, pos = None, b"", 12
    while pos + 8 <= min(length, len(data)):
        size, kind = struct.unpack_from("<II", data, pos)
        chunk = data[pos + 8 : pos + 8 + size]
        if len(chunk) != size:
            raise NotGlb("chunk runs past the end")
        if kind == CHUNK_JSON and doc is None:
            doc = json.loads(chunk.decode("utf-8"))
        elif kind == CHUNK_BIN and not blob:
            blob = bytes(chunk)
        pos += 8 + size
    if doc is None:
        raise NotGlb("no JSON chunk")
    return doc, blob


_OVERFLOW = {"@@+INF@@": "1e999", "@@-INF@@": "-1e999"}


def _overflow_infinities(obj):
    if isinstance(obj, float) and math.isinf(obj):
        return "@@+INF@@" if obj > 0 else "@@-INF@@"
    if isinstance(obj, list):
        return [_overflow_infinities(x) for x in obj]
    if isinstance(obj, dict):
        return {k: _overflow_infinities(v) for k, v in obj.items()}
    return obj


def dump_json(doc: dict, infinity: str = "token", indent: int | None = None) -> str:
    """JSON text of ``doc``. Non-finite floats are written as Python does (NaN, Infinity: not
    JSON) or, with ``infinity="overflow"``, infinities as 1e999, which is valid JSON that parses
    to infinity."""
    seps = (",", ":") if indent is None else None
    if infinity != "overflow":
        return json.dumps(doc, separators=seps, indent=indent)
    text = json.dumps(_overflow_infinities(doc), separators=seps, indent=indent)
    for k, v in _OVERFLOW.items():
        text = text.replace(f'"{k}"', v)
    return text


def build_glb(doc: dict, blob: bytes, infinity: str = "token") -> bytes:
    """(JSON document, BIN bytes) → GLB bytes, chunks padded to 4 bytes as the spec requires."""
    js = dump_json(doc, infinity).encode()
    js += b" " * ((-len(js)) % 4)
    out = struct.pack("<II", len(js), CHUNK_JSON) + js
    if blob:
        b = bytes(blob) + b"\0" * ((-len(blob)) % 4)
        out += struct.pack("<II", len(b), CHUNK_BIN) + b
    return struct.pack("<III", GLB_MAGIC, 2, 12 + len(out)) + out


# --- bases ---------------------------------------------------------------------------------------


def _rich_rig() -> bytes:
    """A small rig with most of what the reader handles: a branching skeleton with a matrix node,
    8 influences (JOINTS_1/WEIGHTS_1), normalized uint8 weights, a sparse accessor, indices, a
    rigid mesh under a joint, an embedded image with material/texture/sampler, STEP/LINEAR/
    CUBICSPLINE channels on every TRS path and two clips."""
    from rigs import axis_angle, strip_mesh

    from bonevat.io.gltf_builder import GltfBuilder

    b = GltfBuilder()
    root = b.node("hips", translation=[0, 0.5, 0])
    spine = b.node("spine", root, translation=[0, 0.5, 0])
    m = np.eye(4)
    m[:3, 3] = [0.3, 0.2, 0]
    arm = b.node("arm", spine, matrix=m.T)  # glTF stores columns
    leg = b.node("leg", root, translation=[0.2, -0.5, 0], rotation=axis_angle([1, 0, 0], 0.1))
    joints_nodes = [root, spine, arm, leg]
    v = 6
    joints = np.tile(np.array([0, 1, 2, 3, 1, 0, 3, 2]), (v, 1))
    weights = np.zeros((v, 8))
    weights[:, :5] = [0.4, 0.25, 0.15, 0.1, 0.1]
    pos = np.stack([np.linspace(-0.2, 0.3, v), np.linspace(0, 1.2, v), np.zeros(v)], 1)
    prim = strip_mesh(b, joints, weights, pos)
    prim["attributes"]["NORMAL"] = b.accessor(np.tile([0.0, 0.0, 1.0], (v, 1)))
    prim["attributes"]["TEXCOORD_0"] = b.accessor(np.stack([np.linspace(0, 1, v), np.zeros(v)], 1))
    # weights as normalized uint8, JOINTS_0 with a sparse override
    prim["attributes"]["WEIGHTS_0"] = b.accessor(np.round(weights[:, :4] * 255), np.uint8, normalized=True)
    prim["attributes"]["WEIGHTS_1"] = b.accessor(np.round(weights[:, 4:] * 255), np.uint8, normalized=True)
    prim["attributes"]["JOINTS_0"] = b.accessor(
        joints[:, :4], np.uint8, sparse={"indices": [1], "values": [[1, 0, 3, 2]]}
    )
    prim["indices"] = b.accessor(np.array([0, 1, 2, 2, 3, 4, 3, 4, 5]), np.uint16)
    prim["material"] = 0
    body = b.mesh("body", [prim])
    b.node("body", mesh=body, skin=0)
    prop = b.mesh("prop", [{"attributes": {"POSITION": b.accessor(pos[:3] * 0.1, bounds=True)}}])
    b.node("prop", arm, mesh=prop)
    binds = np.repeat(np.eye(4)[None], 4, 0)
    binds[:, :3, 3] = [[0, 0.5, 0], [0, 1.0, 0], [0.3, 1.2, 0], [0.2, 0.0, 0]]
    b.skin(joints_nodes, np.linalg.inv(binds))
    png = b"\x89PNG\r\n\x1a\n" + bytes(range(64))
    b.doc["images"] = [{"bufferView": b._view(png), "mimeType": "image/png", "name": "tex"}]
    b.doc["samplers"] = [{"magFilter": 9729, "minFilter": 9729}]
    b.doc["textures"] = [{"source": 0, "sampler": 0}]
    b.doc["materials"] = [{"name": "skin", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    t = np.array([0.0, 0.5, 1.0])
    cubic = np.zeros((9, 3))
    cubic[1::3] = [[1, 1, 1], [1.1, 1.1, 1.1], [1, 1, 1]]
    b.animation(
        "walk",
        [
            (root, "translation", "STEP", t, [[0, 0.5, 0], [0, 0.55, 0], [0, 0.5, 0]]),
            (spine, "rotation", "LINEAR", t, axis_angle([0, 0, 1], [0.0, 0.4, 0.0])),
            (arm, "scale", "CUBICSPLINE", t, cubic),
            (leg, "rotation", "LINEAR", t, axis_angle([1, 0, 0], [0.1, -0.3, 0.1])),
        ],
    )
    b.animation("wave", [(arm, "rotation", "LINEAR", t[:2], axis_angle([0, 1, 0], [0.0, 1.0]))])
    return b.glb()


def _chain(bones: int, ibm: bool = True) -> bytes:
    from rigs import chain_rig

    return chain_rig(bones, ibm=ibm)[0].glb()


#: Every base: name → (GLB bytes factory, relative weight in the default mix).
BASES: dict[str, tuple[Callable[[], bytes], float]] = {
    "chain3": (lambda: _chain(3), 0.2),
    "chain2-noibm": (lambda: _chain(2, ibm=False), 0.05),
    "rich": (_rich_rig, 0.3),
    "RiggedSimple": (lambda: (ASSETS / "RiggedSimple.glb").read_bytes(), 0.22),
    "CesiumMan": (lambda: (ASSETS / "CesiumMan.glb").read_bytes(), 0.18),
    "Soldier": (lambda: (ASSETS / "Soldier.glb").read_bytes(), 0.04),
    "RobotExpressive": (lambda: (ASSETS / "RobotExpressive.glb").read_bytes(), 0.01),
}
#: The quick mix: synthetic rigs and the two small characters.
SMALL_BASES = ("chain3", "chain2-noibm", "rich", "RiggedSimple", "CesiumMan")


@cache
def base_document(name: str) -> tuple[dict, bytes]:
    """The base's (JSON, BIN), parsed once per process; callers copy before mutating."""
    return parse_glb(BASES[name][0]())


# --- mutants -------------------------------------------------------------------------------------


@dataclass
class Mutant:
    """A mutated document and how to write it.

    container : "glb", "gltf-external" (JSON + mutant.bin beside it) or "gltf-datauri"
    byte_ops : edits of the serialized entry file, in order (see :func:`_apply_byte_op`)
    side_files : extra paths in src/: bytes, ``None`` for a directory, ("symlink", target) for a link
    infinity : how infinities are written in the JSON (see :func:`dump_json`)
    """

    seed: int
    base: str
    doc: dict
    blob: bytearray
    container: str = "glb"
    mutations: list[str] = field(default_factory=list)
    byte_ops: list[tuple] = field(default_factory=list)
    side_files: dict[str, object] = field(default_factory=dict)
    infinity: str = "token"

    @property
    def entry_name(self) -> str:
        return f"{ENTRY_STEM}.glb" if self.container == "glb" else f"{ENTRY_STEM}.gltf"

    def describe(self) -> str:
        return f"seed {self.seed}, base {self.base} ({self.container}): " + "; ".join(self.mutations)


def _fill(obj, subs: dict[str, str]):
    if isinstance(obj, str):
        for k, v in subs.items():
            obj = obj.replace(k, v)
        return obj
    if isinstance(obj, list):
        return [_fill(x, subs) for x in obj]
    if isinstance(obj, dict):
        return {k: _fill(v, subs) for k, v in obj.items()}
    return obj


def _glb_chunks(data: bytes) -> list[int]:
    """Byte offsets of each chunk header in a GLB (as far as the headers can be followed)."""
    out, pos = [], 12
    while pos + 8 <= len(data):
        out.append(pos)
        pos += 8 + struct.unpack_from("<I", data, pos)[0]
    return out


def _apply_byte_op(data: bytes, op: tuple) -> bytes:
    kind = op[0]
    if kind == "truncate":  # ("truncate", fraction of the file kept)
        return data[: int(len(data) * op[1])]
    if kind == "u32":  # ("u32", "header"|"chunk0"|"chunk1", field index, value)
        where, index, value = op[1], op[2], op[3]
        if where == "header":
            pos = 0
        else:
            chunks = _glb_chunks(data)
            n = int(where[-1])
            if n >= len(chunks):
                return data
            pos = chunks[n]
        pos += 4 * index
        if pos + 4 > len(data):
            return data
        return data[:pos] + struct.pack("<I", value & 0xFFFFFFFF) + data[pos + 4 :]
    if kind == "flip":  # ("flip", fraction, xor)
        pos = min(int(len(data) * op[1]), len(data) - 1)
        return data[:pos] + bytes([data[pos] ^ op[2]]) + data[pos + 1 :]
    if kind == "append":
        return data + op[1]
    if kind == "prepend":
        return op[1] + data
    if kind == "replace":  # whole-file replacement (JSON text mutations)
        return op[1]
    raise ValueError(kind)


def serialize(m: Mutant, src: Path, outside: Path) -> dict[str, bytes]:
    """The mutant's files (name → bytes) with placeholders filled in for this layout."""
    canary = outside / CANARY_NAME
    doc = _fill(m.doc, {CANARY_ABS: str(canary), SRC_ABS: str(src)})
    blob = bytes(m.blob)
    files: dict[str, bytes] = {}
    if m.container == "glb":
        data = build_glb(doc, blob, m.infinity)
    else:
        if m.container == "gltf-external":
            files[f"{ENTRY_STEM}.bin"] = blob
        data = dump_json(doc, m.infinity, indent=1).encode()
    for op in m.byte_ops:
        data = _apply_byte_op(data, op)
    files[m.entry_name] = data
    return files


def materialize(m: Mutant, root: Path) -> Path:
    """Write ``m`` under ``root`` (src/, outside/canary.bin); returns the entry file's path."""
    src, outside = root / "src", root / "outside"
    src.mkdir(parents=True, exist_ok=True)
    outside.mkdir(parents=True, exist_ok=True)
    # the canary is a valid copy of the BIN, so a reader that follows a URI to it would succeed
    (outside / CANARY_NAME).write_bytes(bytes(m.blob) + CANARY_MARKER * 4)
    for name, data in serialize(m, src, outside).items():
        (src / name).write_bytes(data)
    for name, what in m.side_files.items():
        p = src / name
        if what is None:
            p.mkdir(exist_ok=True)
        elif isinstance(what, tuple) and what[0] == "symlink":
            if not p.is_symlink():
                os.symlink(_fill(what[1], {CANARY_ABS: str(outside / CANARY_NAME)}), p)
        else:
            p.write_bytes(what)
    return src / m.entry_name


# --- locating things in a document ---------------------------------------------------------------


def find(doc, pattern: str) -> list[tuple[object, object]]:
    """(container, key) pairs matching a dotted pattern; ``*`` matches every list item or dict key.

    ``find(doc, "nodes.*.children.*")`` → every child link of every node.
    """
    found = [(None, None, doc)]
    for token in pattern.split("."):
        nxt = []
        for _, _, obj in found:
            if token == "*":
                items = (
                    enumerate(obj) if isinstance(obj, list) else obj.items() if isinstance(obj, dict) else ()
                )
                nxt += [(obj, k, v) for k, v in items]
            elif isinstance(obj, dict) and token in obj:
                nxt.append((obj, token, obj[token]))
        found = nxt
    return [(c, k) for c, k, _ in found]


def _coll_len(doc: dict, name: str) -> int:
    v = doc.get(name)
    return len(v) if isinstance(v, list) else 0


#: Index links: pattern → the collection they index ("@samplers" = the animation's own samplers).
LINKS = {
    "scene": "scenes",
    "scenes.*.nodes.*": "nodes",
    "nodes.*.children.*": "nodes",
    "nodes.*.mesh": "meshes",
    "nodes.*.skin": "skins",
    "skins.*.joints.*": "nodes",
    "skins.*.skeleton": "nodes",
    "skins.*.inverseBindMatrices": "accessors",
    "meshes.*.primitives.*.attributes.*": "accessors",
    "meshes.*.primitives.*.indices": "accessors",
    "meshes.*.primitives.*.material": "materials",
    "materials.*.pbrMetallicRoughness.baseColorTexture.index": "textures",
    "textures.*.source": "images",
    "textures.*.sampler": "samplers",
    "images.*.bufferView": "bufferViews",
    "animations.*.channels.*.sampler": "@samplers",
    "animations.*.channels.*.target.node": "nodes",
    "animations.*.samplers.*.input": "accessors",
    "animations.*.samplers.*.output": "accessors",
    "accessors.*.bufferView": "bufferViews",
    "accessors.*.sparse.indices.bufferView": "bufferViews",
    "accessors.*.sparse.values.bufferView": "bufferViews",
    "bufferViews.*.buffer": "buffers",
}

NAMED = ("nodes", "meshes", "skins", "animations", "materials", "images", "textures", "scenes", "accessors")


def _bad_index(rng: random.Random, n: int):
    return rng.choice(
        [
            n,
            n + 1,
            n + 1000,
            2**31 - 1,
            2**32,
            2**63,
            -1,
            -(2**31),
            "0",
            "1",
            0.5,
            1.0,
            1e300,
            True,
            None,
            [0],
            {},
        ]
    )


def _bad_number(rng: random.Random, current):
    cur = current if isinstance(current, int | float) and not isinstance(current, bool) else 4
    return rng.choice(
        [
            0,
            1,
            -1,
            2,
            3,
            cur - 1,
            cur + 1,
            cur * 2,
            cur + 4096,
            2**31,
            2**32 + 1,
            2**53,
            10**8,
            10**12,
            10**30,
            -(2**31),
            0.5,
            float(cur) + 0.5,
            math.nan,
            math.inf,
            "4",
            None,
            [cur],
            True,
        ]
    )


def _accessor_slots(m: Mutant, index: int) -> tuple[list[int], str, int] | None:
    """Byte offsets in the BIN of every component of accessor ``index``, its struct code and width."""
    doc = m.doc
    try:
        acc = doc["accessors"][index]
        bv = doc["bufferViews"][acc["bufferView"]]
        if bv.get("buffer", 0) != 0:
            return None
        code = {5120: "b", 5121: "B", 5122: "h", 5123: "H", 5125: "I", 5126: "f"}[acc["componentType"]]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}[acc["type"]]
        item = struct.calcsize(code)
        stride = bv.get("byteStride") or item * width
        start = bv.get("byteOffset", 0) + acc.get("byteOffset", 0)
        # only the elements the BIN can hold: an earlier mutation may have made the count huge
        count = min(int(acc["count"]), max(0, len(m.blob) - start) // max(stride, 1) + 1)
        slots = [start + e * stride + c * item for e in range(count) for c in range(width)]
    except (KeyError, IndexError, TypeError, ValueError):
        return None
    slots = [s for s in slots if s + item <= len(m.blob)]
    return (slots, code, width) if slots else None


def _write(m: Mutant, pos: int, code: str, value) -> None:
    if code == "f":
        struct.pack_into("<f", m.blob, pos, value)
    else:
        bits = struct.calcsize(code) * 8
        struct.pack_into("<" + code.upper(), m.blob, pos, int(value) % (1 << bits))


def _accessors_where(m: Mutant, pattern: str) -> list[int]:
    out = []
    for c, k in find(m.doc, pattern):
        v = c[k]
        if isinstance(v, int) and not isinstance(v, bool):
            out.append(v)
    return sorted(set(out))


# --- the mutations -------------------------------------------------------------------------------
# Each takes (rng, mutant), edits the mutant in place and returns a description, or None when it
# does not apply to this document (the caller then draws another).

Mutation = Callable[[random.Random, Mutant], str | None]
MUTATIONS: dict[str, tuple[Mutation, float]] = {}


def mutation(weight: float = 1.0):
    def register(fn: Mutation) -> Mutation:
        MUTATIONS[fn.__name__.removeprefix("m_")] = (fn, weight)
        return fn

    return register


@mutation(3.0)
def m_index_link(rng, m):
    patterns = [p for p in LINKS if find(m.doc, p)]
    if not patterns:
        return None
    pattern = rng.choice(patterns)
    c, k = rng.choice(find(m.doc, pattern))
    coll = LINKS[pattern]
    n = 4 if coll.startswith("@") else _coll_len(m.doc, coll)
    old, c[k] = c[k], _bad_index(rng, n)
    return f"{pattern} [{k}] {old!r} → {c[k]!r} (of {n})"


@mutation(3.0)
def m_accessor_field(rng, m):
    accs = m.doc.get("accessors") or []
    if not accs:
        return None
    i = rng.randrange(len(accs))
    a = accs[i]
    key = rng.choice(["count", "byteOffset", "componentType", "type", "normalized", "min", "max"])
    old = a.get(key)
    if key == "componentType":
        a[key] = rng.choice([5120, 5121, 5122, 5123, 5124, 5125, 5126, 5130, 0, -1, "5126", None, 5126.5])
    elif key == "type":
        a[key] = rng.choice(
            ["SCALAR", "VEC2", "VEC3", "VEC4", "MAT2", "MAT3", "MAT4", "VEC5", "", None, 3, "vec3"]
        )
    elif key == "normalized":
        a[key] = rng.choice([True, False, "yes", 1, None])
    elif key in ("min", "max"):
        a[key] = rng.choice([[math.nan], [math.inf] * 3, [], "0", None, [1e308] * 16])
    else:
        a[key] = _bad_number(rng, old)
    return f"accessor {i}.{key} {old!r} → {a[key]!r}"


@mutation(1.5)
def m_accessor_no_view(rng, m):
    """A zero-filled accessor (no bufferView) with a huge count."""
    accs = m.doc.get("accessors") or []
    if not accs:
        return None
    i = rng.randrange(len(accs))
    accs[i].pop("bufferView", None)
    accs[i]["count"] = rng.choice([10**6, 10**8, 10**9, 10**12, 2**31, 2**40])
    return f"accessor {i} without bufferView, count {accs[i]['count']}"


@mutation(1.0)
def m_sparse(rng, m):
    accs = m.doc.get("accessors") or []
    views = _coll_len(m.doc, "bufferViews")
    if not accs or not views:
        return None
    i = rng.randrange(len(accs))
    a = accs[i]
    sp = {
        "count": rng.choice([1, 2, a.get("count", 1), 10**9, 0, -1, "1", None]),
        "indices": {
            "bufferView": rng.randrange(views),
            "componentType": rng.choice([5121, 5123, 5125, 5126, 7]),
        },
        "values": {"bufferView": rng.choice([rng.randrange(views), views + 3, -1])},
    }
    if rng.random() < 0.3:
        del sp[rng.choice(["indices", "values"])]
    a["sparse"] = sp
    return f"accessor {i} sparse {sp}"


@mutation(2.5)
def m_buffer_view_field(rng, m):
    views = m.doc.get("bufferViews") or []
    if not views:
        return None
    i = rng.randrange(len(views))
    key = rng.choice(["byteOffset", "byteLength", "byteStride", "byteStride", "buffer"])
    old = views[i].get(key)
    if key == "byteStride":
        views[i][key] = rng.choice([0, 1, 2, 3, 5, 252, 256, -4, 10**9, 2**32, 4.5, "12", None])
    else:
        views[i][key] = _bad_number(rng, old)
    return f"bufferView {i}.{key} {old!r} → {views[i][key]!r}"


@mutation(1.0)
def m_buffer_field(rng, m):
    bufs = m.doc.get("buffers") or []
    if not bufs:
        return None
    i = rng.randrange(len(bufs))
    old = bufs[i].get("byteLength")
    bufs[i]["byteLength"] = _bad_number(rng, old)
    if rng.random() < 0.3:
        m.doc["buffers"].append(copy.deepcopy(bufs[i]))
        return f"buffer {i}.byteLength {old!r} → {bufs[i]['byteLength']!r}, buffer duplicated"
    return f"buffer {i}.byteLength {old!r} → {bufs[i]['byteLength']!r}"


def _bad_vector(rng: random.Random, n: int):
    kind = rng.choice(["nan", "inf", "huge", "zero", "neg", "short", "long", "string", "null", "denormal"])
    v = [rng.choice([0.0, 0.5, 1.0]) for _ in range(n)]
    j = rng.randrange(n)
    if kind == "nan":
        v[j] = math.nan
    elif kind == "inf":
        v[j] = rng.choice([math.inf, -math.inf])
    elif kind == "huge":
        v = [rng.choice([1e308, -1e308, 1e38, 3.4e38, 1e30]) for _ in range(n)]
    elif kind == "zero":
        v = [0.0] * n
    elif kind == "neg":
        v = [-x - 1 for x in v]
    elif kind == "short":
        v = v[: n - 1]
    elif kind == "long":
        v = [*v, 1.0]
    elif kind == "string":
        v[j] = "1"
    elif kind == "null":
        return None if rng.random() < 0.5 else [None] * n
    else:
        v[j] = 5e-324
    return v


def _bad_matrix(rng: random.Random):
    m = np.eye(4)
    kind = rng.choice(["singular", "zero", "non-affine", "nan", "inf", "huge", "shear", "mirror", "tiny"])
    if kind == "singular":
        m[0] = m[1]
    elif kind == "zero":
        m[:] = 0
    elif kind == "non-affine":
        m[3, :3] = [0.5, 0.0, 0.2]
    elif kind == "nan":
        m[rng.randrange(4), rng.randrange(4)] = math.nan
    elif kind == "inf":
        m[rng.randrange(3), 3] = math.inf
    elif kind == "huge":
        m[:3, :3] *= 1e300
    elif kind == "shear":
        m[0, 1] = 3.0
    elif kind == "mirror":
        m[0, 0] = -1
    else:
        m[:3, :3] *= 1e-300
    return kind, m.T.ravel().tolist()


@mutation(3.0)
def m_trs(rng, m):
    nodes = m.doc.get("nodes") or []
    if not nodes:
        return None
    i = rng.randrange(len(nodes))
    n = nodes[i]
    key = rng.choice(["translation", "rotation", "rotation", "scale", "matrix", "matrix"])
    if key == "matrix":
        kind, n["matrix"] = _bad_matrix(rng)
        if rng.random() < 0.3:
            n["rotation"] = [0, 0, 0, 1]  # both matrix and TRS
        return f"node {i} matrix {kind}"
    if key == "rotation" and rng.random() < 0.5:
        n[key] = rng.choice([[0, 0, 0, 0], [1, 1, 1, 1], [1e10, 0, 0, 1e10], [0, 0, 0, 1e-30], [-0.0] * 4])
    elif key == "scale" and rng.random() < 0.4:
        n[key] = rng.choice([[0, 0, 0], [0, 1, 1], [-1, 1, 1], [1e-30, 1e-30, 1e-30], [1e30, 1, 1]])
    else:
        n[key] = _bad_vector(rng, 4 if key == "rotation" else 3)
    return f"node {i} {key} → {n[key]!r}"


@mutation(2.0)
def m_hierarchy(rng, m):
    nodes = m.doc.get("nodes") or []
    if len(nodes) < 2:
        return None
    kind = rng.choice(
        ["cycle", "two-parents", "self", "duplicate-child", "root-also-child", "orphan-children"]
    )
    parents = {c: i for i, n in enumerate(nodes) for c in n.get("children", []) if isinstance(c, int)}
    if kind == "cycle":
        leaf = rng.choice([i for i in range(len(nodes)) if i in parents] or [1])
        top = leaf
        while top in parents:
            top = parents[top]
        nodes[leaf].setdefault("children", []).append(top)
        return f"cycle: node {top} made a child of its descendant {leaf}"
    if kind == "two-parents":
        child = rng.choice(list(parents) or [1])
        other = rng.choice([i for i in range(len(nodes)) if i != child and i != parents.get(child)])
        nodes[other].setdefault("children", []).append(child)
        return f"node {child} gets a second parent {other}"
    if kind == "self":
        i = rng.randrange(len(nodes))
        nodes[i].setdefault("children", []).append(i)
        return f"node {i} is its own child"
    if kind == "duplicate-child":
        i = rng.choice([p for p in range(len(nodes)) if nodes[p].get("children")] or [0])
        ch = nodes[i].setdefault("children", [1])
        ch.append(ch[0])
        return f"node {i} lists child {ch[0]} twice"
    if kind == "root-also-child":
        scenes = m.doc.get("scenes") or [{}]
        child = rng.choice(list(parents) or [1])
        scenes[0].setdefault("nodes", []).append(child)
        return f"node {child} is a scene root and a child"
    i = rng.randrange(len(nodes))
    nodes[i]["children"] = rng.choice([[], "0", [None], [1.5], {}, list(range(len(nodes)))])
    return f"node {i} children → {nodes[i]['children']!r}"


@mutation(2.0)
def m_skin_joints(rng, m):
    skins = m.doc.get("skins") or []
    if not skins:
        return None
    i = rng.randrange(len(skins))
    s = skins[i]
    joints = s.get("joints") or [0]
    nn = _coll_len(m.doc, "nodes")
    kind = rng.choice(
        ["duplicate", "range", "negative", "empty", "mesh-node", "many", "unrelated", "skeleton"]
    )
    if kind == "duplicate" and len(joints) > 1:
        joints[rng.randrange(1, len(joints))] = joints[0]
    elif kind == "range":
        joints[rng.randrange(len(joints))] = nn + rng.choice([0, 1, 100])
    elif kind == "negative":
        joints[rng.randrange(len(joints))] = -1
    elif kind == "empty":
        s["joints"] = []
    elif kind == "mesh-node":
        mesh_nodes = [k for k, n in enumerate(m.doc.get("nodes", [])) if "mesh" in n]
        if mesh_nodes:
            joints[-1] = mesh_nodes[0]
    elif kind == "many":
        s["joints"] = joints * rng.choice([10, 700, 3000])
    elif kind == "unrelated":
        m.doc["nodes"].append({"name": "stray"})
        joints[-1] = nn
    else:
        s["skeleton"] = _bad_index(rng, nn)
    return f"skin {i} joints: {kind}"


@mutation(1.0)
def m_interpolation(rng, m):
    found = find(m.doc, "animations.*.samplers.*")
    if not found:
        return None
    c, k = rng.choice(found)
    c[k]["interpolation"] = rng.choice(
        ["CUBICSPLINE", "STEP", "LINEAR", "linear", "CUBIC", "", None, 5, ["STEP"]]
    )
    return f"sampler interpolation → {c[k]['interpolation']!r}"


@mutation(2.0)
def m_channel(rng, m):
    anims = m.doc.get("animations") or []
    if not anims:
        return None
    ai = rng.randrange(len(anims))
    a = anims[ai]
    chans = a.get("channels") or []
    kind = rng.choice(["path", "node", "no-target", "sampler", "swap-io", "twin", "empty", "no-samplers"])
    if kind == "empty":
        a["channels"] = []
        return f"animation {ai} has no channels"
    if kind == "no-samplers":
        a["samplers"] = []
        return f"animation {ai} has no samplers"
    if not chans:
        return None
    ci = rng.randrange(len(chans))
    ch = chans[ci]
    if kind == "path":
        ch.setdefault("target", {})["path"] = rng.choice(
            ["weights", "translation", "rotation", "scale", "pointer", "", None, 3, "matrix"]
        )
    elif kind == "node":
        ch.setdefault("target", {})["node"] = _bad_index(rng, _coll_len(m.doc, "nodes"))
    elif kind == "no-target":
        ch.pop("target", None)
    elif kind == "sampler":
        ch["sampler"] = _bad_index(rng, len(a.get("samplers", [])))
    elif kind == "swap-io":
        s = a["samplers"][ch["sampler"]] if isinstance(ch.get("sampler"), int) else None
        if not s:
            return None
        s["input"], s["output"] = s.get("output"), s.get("input")
    else:
        chans.append(copy.deepcopy(ch))
    return f"animation {ai} channel {ci}: {kind} → {ch!r}"


@mutation(3.0)
def m_key_times(rng, m):
    inputs = _accessors_where(m, "animations.*.samplers.*.input")
    rng.shuffle(inputs)
    for i in inputs:
        slots = _accessor_slots(m, i)
        if not slots or slots[1] != "f":
            continue
        pos = slots[0]
        kind = rng.choice(
            [
                "decreasing",
                "equal",
                "first-1e9",
                "last-1e4",
                "last-1e6",
                "nan",
                "inf",
                "1e30",
                "negative",
                "tiny-steps",
                "denormal",
            ]
        )
        vals = [struct.unpack_from("<f", m.blob, p)[0] for p in pos]
        if kind == "decreasing":
            vals = vals[::-1]
        elif kind == "equal":
            vals = [vals[0]] * len(vals)
        elif kind == "first-1e9":
            vals[0] = -1e9
        elif kind == "last-1e4":
            vals[-1] = 1e4
        elif kind == "last-1e6":
            vals[-1] = 1e6
        elif kind == "nan":
            vals[rng.randrange(len(vals))] = math.nan
        elif kind == "inf":
            vals[-1] = math.inf
        elif kind == "1e30":
            vals[-1] = 1e30
        elif kind == "negative":
            vals = [v - 5.0 for v in vals]
        elif kind == "tiny-steps":
            vals = [k * 1e-7 for k in range(len(vals))]
        else:
            vals = [k * 1e-44 for k in range(len(vals))]
        for p, v in zip(pos, vals, strict=True):
            _write(m, p, "f", v)
        return f"key times of accessor {i}: {kind}"
    return None


def _poison_floats(rng, m: Mutant, accessors: list[int], what: str) -> str | None:
    rng.shuffle(accessors)
    for i in accessors:
        slots = _accessor_slots(m, i)
        if not slots or slots[1] != "f":
            continue
        pos, _, width = slots
        value = rng.choice([math.nan, math.inf, -math.inf, 1e30, -3.4e38, 3.4e38, 0.0, 1e-45])
        scope = rng.choice(["one", "element", "all"])
        if scope == "one":
            chosen = [rng.choice(pos)]
        elif scope == "element":
            e = rng.randrange(len(pos) // width)
            chosen = pos[e * width : (e + 1) * width]
        else:
            chosen = pos
        for p in chosen:
            _write(m, p, "f", value)
        return f"{what} accessor {i}: {scope} → {value!r}"
    return None


@mutation(2.0)
def m_ibm_values(rng, m):
    return _poison_floats(rng, m, _accessors_where(m, "skins.*.inverseBindMatrices"), "inverse bind matrices")


@mutation(1.5)
def m_output_values(rng, m):
    return _poison_floats(rng, m, _accessors_where(m, "animations.*.samplers.*.output"), "animation output")


@mutation(1.5)
def m_vertex_floats(rng, m):
    what = rng.choice(["POSITION", "NORMAL", "WEIGHTS_0", "TEXCOORD_0"])
    return _poison_floats(rng, m, _accessors_where(m, f"meshes.*.primitives.*.attributes.{what}"), what)


@mutation(2.0)
def m_joint_indices(rng, m):
    accs = _accessors_where(m, "meshes.*.primitives.*.attributes.JOINTS_0")
    for i in accs:
        slots = _accessor_slots(m, i)
        if not slots or slots[1] == "f":
            continue
        pos, code, _ = slots
        n_joints = max((len(s.get("joints", [])) for s in m.doc.get("skins", [])), default=1)
        value = rng.choice([n_joints, n_joints + 1, 255, 127, 128, 2047, 2048, 65535, -1])
        for p in rng.sample(pos, min(len(pos), rng.choice([1, 4, len(pos)]))):
            _write(m, p, code, value)
        return f"JOINTS_0 accessor {i}: indices → {value}"
    return None


@mutation(1.5)
def m_weights(rng, m):
    accs = _accessors_where(m, "meshes.*.primitives.*.attributes.WEIGHTS_0")
    for i in accs:
        slots = _accessor_slots(m, i)
        if not slots:
            continue
        pos, code, width = slots
        kind = rng.choice(["negative", "zero-vertex", "all-zero", "huge"])
        if code != "f" and kind in ("negative", "huge"):
            kind = "all-zero"
        if kind == "negative":
            for p in rng.sample(pos, min(len(pos), 8)):
                _write(m, p, "f", -rng.choice([0.5, 1.0, 1e30]))
        elif kind == "zero-vertex":
            e = rng.randrange(len(pos) // width)
            for p in pos[e * width : (e + 1) * width]:
                _write(m, p, code, 0)
        elif kind == "all-zero":
            for p in pos:
                _write(m, p, code, 0)
        else:
            for p in pos[:width]:
                _write(m, p, "f", 1e38)
        return f"WEIGHTS_0 accessor {i}: {kind}"
    return None


@mutation(1.0)
def m_bin_bytes(rng, m):
    if not m.blob:
        return None
    n = rng.choice([1, 4, 64])
    for _ in range(n):
        p = rng.randrange(len(m.blob))
        m.blob[p] = rng.randrange(256)
    return f"{n} random BIN bytes"


@mutation(1.0)
def m_bin_truncate(rng, m):
    if not m.blob:
        return None
    keep = rng.randrange(len(m.blob))
    del m.blob[keep:]
    return f"BIN cut to {keep} bytes (buffer still declares the old length)"


@mutation(1.0)
def m_extensions(rng, m):
    ext = rng.choice(
        [
            "EXT_unknown_thing",
            "KHR_draco_mesh_compression",
            "EXT_meshopt_compression",
            "KHR_mesh_quantization",
            "KHR_texture_transform",
            "KHR_materials_variants",
            5,
            None,
            "",
        ]
    )
    where = rng.choice(["required", "used", "both", "not-a-list"])
    if where == "not-a-list":
        m.doc["extensionsRequired"] = rng.choice(["KHR_draco_mesh_compression", {}, 7])
    else:
        if where in ("required", "both"):
            m.doc.setdefault("extensionsRequired", []).append(ext)
        if where in ("used", "both"):
            m.doc.setdefault("extensionsUsed", []).append(ext)
    return f"extensions {where}: {ext!r}"


#: URIs that must never reach outside the source folder, or that are malformed.
URIS = [
    f"../outside/{CANARY_NAME}",
    f"../../outside/{CANARY_NAME}",
    f"src/../../outside/{CANARY_NAME}",
    CANARY_ABS,
    f"file://{CANARY_ABS}",
    f"%2e%2e/outside/{CANARY_NAME}",
    f"%2E%2E%2Foutside%2F{CANARY_NAME}",
    f"..%5coutside%5c{CANARY_NAME}",
    f"./%2e%2e/./outside/{CANARY_NAME}",
    "../../../../../../../../etc/passwd",
    "/etc/passwd",
    "/dev/zero",
    "/dev/urandom",
    "/proc/self/environ",
    "/proc/self/mem",
    "%2fetc%2fpasswd",
    ".",
    "",
    "sub",
    f"{SRC_ABS}",
    "data:",
    "data:application/octet-stream;base64,@@@@",
    "data:application/octet-stream;base64",
    "data:;base64,AAAA",
    "data:image/png,not-base64",
    "data:application/gltf-buffer;base64," + "A" * 7,
    "http://example.invalid/x.bin",
    "C:\\Windows\\win.ini",
    "a\x00b.bin",
    "x" * 5000 + ".bin",
    "missing.bin",
]


@mutation(2.5)
def m_uri(rng, m):
    target = rng.choice(["buffer", "image", "image"])
    uri = rng.choice(URIS)
    if uri == "sub":
        m.side_files["sub"] = None
    if target == "buffer":
        bufs = m.doc.get("buffers") or []
        if not bufs:
            return None
        bufs[0]["uri"] = uri
    else:
        images = m.doc.setdefault("images", [])
        if not images:
            images.append({"mimeType": "image/png"})
            m.doc.setdefault("textures", []).append({"source": len(images) - 1})
        img = images[rng.randrange(len(images))]
        img.pop("bufferView", None)
        img["uri"] = uri
    shown = uri if len(uri) < 80 else uri[:40] + f"...({len(uri)} chars)"
    return f"{target} uri → {shown!r}"


@mutation(0.5)
def m_symlink(rng, m):
    """A URI naming a file inside the source folder that is a link to a file outside it."""
    m.side_files["link.bin"] = ("symlink", CANARY_ABS)
    images = m.doc.setdefault("images", [])
    if rng.random() < 0.5 and m.doc.get("buffers"):
        m.doc["buffers"][0]["uri"] = "link.bin"
        return "buffer uri → link.bin, a symlink to a file outside the source folder"
    if not images:
        images.append({"mimeType": "image/png"})
    images[0].pop("bufferView", None)
    images[0]["uri"] = "link.bin"
    return "image uri → link.bin, a symlink to a file outside the source folder"


BAD_NAMES = [
    "line1\nline2",
    "cr\rreturn",
    "nul\x00byte",
    "esc\x1b[31mred\x1b[0m",
    "tab\there",
    "sep\u2028para\u2029",
    "x" * 20000,
    "\ud800",  # a lone surrogate
    "ünïcødé 名前 ‮rtl",
    "",
    5,
    None,
    ["list"],
    {"a": 1},
]


@mutation(2.0)
def m_name(rng, m):
    coll = rng.choice([c for c in NAMED if m.doc.get(c)] or ["nodes"])
    items = m.doc.get(coll) or []
    if not items:
        return None
    i = rng.randrange(len(items))
    name = rng.choice(BAD_NAMES)
    if isinstance(items[i], dict):
        items[i]["name"] = name
    if rng.random() < 0.2 and coll == "nodes" and len(items) > 1:
        items[(i + 1) % len(items)]["name"] = name  # duplicate names
    shown = name if not isinstance(name, str) or len(name) < 60 else f"{len(name)} chars"
    return f"{coll} {i} name → {shown!r}"


@mutation(2.0)
def m_type_confusion(rng, m):
    """Any field of any object replaced by a value of the wrong type, or deleted."""
    spots = []

    def walk(obj, path):
        if isinstance(obj, dict):
            for k, v in obj.items():
                spots.append((obj, k, f"{path}.{k}"))
                walk(v, f"{path}.{k}")
        elif isinstance(obj, list) and len(obj) < 64:
            for k, v in enumerate(obj):
                spots.append((obj, k, f"{path}[{k}]"))
                walk(v, f"{path}[{k}]")

    for key in m.doc:
        if key != "buffers" or rng.random() < 0.2:  # a data URI is one long string, not structure
            spots.append((m.doc, key, key))
            walk(m.doc[key], key)
    if not spots:
        return None
    c, k, path = rng.choice(spots)
    if isinstance(c, dict) and rng.random() < 0.3:
        del c[k]
        return f"{path} deleted"
    c[k] = rng.choice([None, [], {}, "x", 0, -1, 1e308, math.nan, True, [None], [[]], {"": None}, "0"])
    return f"{path} → {c[k]!r}"


@mutation(1.0)
def m_toplevel(rng, m):
    kind = rng.choice(["asset-version", "no-asset", "scene", "scenes", "primitive-mode", "morph-targets"])
    if kind == "asset-version":
        m.doc.setdefault("asset", {})["version"] = rng.choice(["1.0", "3.0", "2", 2.0, None, "", "2.0.1"])
        return f"asset.version → {m.doc['asset']['version']!r}"
    if kind == "no-asset":
        m.doc.pop("asset", None)
        return "asset deleted"
    if kind == "scene":
        m.doc["scene"] = _bad_index(rng, _coll_len(m.doc, "scenes"))
        return f"scene → {m.doc['scene']!r}"
    if kind == "scenes":
        m.doc["scenes"] = rng.choice([[], [{}], [{"nodes": []}], [{"nodes": [10**6]}], None])
        return f"scenes → {m.doc['scenes']!r}"
    prims = find(m.doc, "meshes.*.primitives.*")
    if not prims:
        return None
    c, k = rng.choice(prims)
    if kind == "primitive-mode":
        c[k]["mode"] = rng.choice([0, 1, 2, 3, 5, 6, 7, -1, "4", None])
        return f"primitive mode → {c[k]['mode']!r}"
    c[k]["targets"] = rng.choice([[{"POSITION": 0}], [{}], "x", [{"POSITION": 10**6}]])
    return f"primitive targets → {c[k]['targets']!r}"


# --- byte-level mutations of the serialized file --------------------------------------------------


def glb_byte_op(rng: random.Random) -> tuple[tuple, str]:
    kind = rng.choice(
        [
            "truncate",
            "truncate",
            "length",
            "version",
            "magic",
            "chunk-length",
            "chunk-type",
            "flip",
            "trailing",
            "extra-chunk",
        ]
    )
    if kind == "truncate":
        f = rng.choice([rng.random(), rng.random() * 0.02, 0.999])
        return ("truncate", f), f"file truncated to {f:.4f} of its length"
    if kind == "length":
        v = rng.choice([0, 12, 19, 2**31, 2**32 - 1, 100])
        return ("u32", "header", 2, v), f"GLB header length → {v}"
    if kind == "version":
        v = rng.choice([0, 1, 3])
        return ("u32", "header", 1, v), f"GLB version → {v}"
    if kind == "magic":
        return ("u32", "header", 0, 0x46546C66), "GLB magic altered"
    if kind == "chunk-length":
        chunk = rng.choice(["chunk0", "chunk1"])
        v = rng.choice([0, 1, 3, 7, 2**31, 2**32 - 1, 2**32 - 8])
        return ("u32", chunk, 0, v), f"{chunk} length → {v}"
    if kind == "chunk-type":
        chunk = rng.choice(["chunk0", "chunk1"])
        v = rng.choice([CHUNK_BIN, CHUNK_JSON, 0, 0x12345678])
        return ("u32", chunk, 1, v), f"{chunk} type → {v:#x}"
    if kind == "flip":
        f = rng.random() * 0.05
        return ("flip", f, rng.randrange(1, 256)), f"one byte at {f:.4f} of the file flipped"
    if kind == "trailing":
        return ("append", b"\x00garbage" * 3), "trailing garbage after the chunks"
    chunk = struct.pack("<II", 8, 0x41424344) + b"unknown!"
    return ("append", chunk), "an unknown trailing chunk"


def gltf_text_op(rng: random.Random, text: bytes) -> tuple[tuple, str]:
    kind = rng.choice(
        [
            "truncate",
            "bom",
            "invalid-utf8",
            "top-array",
            "top-null",
            "deep",
            "huge-number",
            "duplicate-keys",
            "latin1",
        ]
    )
    if kind == "truncate":
        f = rng.random()
        return ("truncate", f), f"JSON truncated to {f:.3f}"
    if kind == "bom":
        return ("prepend", b"\xef\xbb\xbf"), "UTF-8 BOM before the JSON"
    if kind == "invalid-utf8":
        return ("replace", text.replace(b'"asset"', b'"\xff\xfeasset"', 1)), "invalid UTF-8 in a key"
    if kind == "top-array":
        return ("replace", b"[" + text + b"]"), "top level is an array"
    if kind == "top-null":
        return ("replace", rng.choice([b"null", b"0", b'"x"', b"", b"{}"])), "top level is not an object"
    if kind == "deep":
        depth = rng.choice([1000, 100000])
        nest = b"[" * depth + b"]" * depth
        return ("replace", text.replace(b"{", b'{"extras":' + nest + b",", 1)), f"extras nested {depth} deep"
    if kind == "huge-number":
        return ("replace", text.replace(b'"count":', b'"count":1e999999,"_c":', 1)), "count 1e999999 (inf)"
    if kind == "duplicate-keys":
        return ("replace", text.replace(b"{", b'{"accessors":7,', 1)), "duplicate top-level key"
    return ("replace", text.replace(b'"asset"', b'"\xe9asset"', 1)), "Latin-1 byte in the JSON"


# --- drawing a mutant ----------------------------------------------------------------------------


def _pick(rng: random.Random, table: dict[str, tuple[object, float]], allowed=None) -> str:
    names = [n for n in table if allowed is None or n in allowed]
    return rng.choices(names, weights=[table[n][1] for n in names])[0]


def make_mutant(seed: int, bases: tuple[str, ...] | None = None) -> Mutant:
    """The mutant of ``seed``: the same seed gives the same mutant, in any process."""
    rng = random.Random(seed)
    base = _pick(rng, BASES, bases)
    doc, blob = base_document(base)
    m = Mutant(seed, base, copy.deepcopy(doc), bytearray(blob))
    m.container = rng.choices(["glb", "gltf-external", "gltf-datauri"], weights=[0.7, 0.2, 0.1])[0]
    if m.container != "glb" and m.doc.get("buffers"):
        m.doc["buffers"][0]["uri"] = (
            f"{ENTRY_STEM}.bin"
            if m.container == "gltf-external"
            else "data:application/octet-stream;base64," + base64.b64encode(bytes(m.blob)).decode()
        )
    m.infinity = rng.choice(["token", "overflow", "overflow"])
    count = rng.choices([1, 2, 3], weights=[0.6, 0.25, 0.15])[0]
    byte_level = rng.random() < 0.12
    for _ in range(count if not byte_level else max(0, count - 1)):
        for _attempt in range(20):
            name = _pick(rng, MUTATIONS)
            try:
                what = MUTATIONS[name][0](rng, m)
            except (AttributeError, KeyError, IndexError, TypeError, ValueError, struct.error):
                what = None  # an earlier mutation broke the structure this one expects
            if what:
                m.mutations.append(f"{name}: {what}")
                break
    if byte_level:
        if m.container == "glb":
            op, what = glb_byte_op(rng)
        else:
            op, what = gltf_text_op(rng, dump_json(m.doc, m.infinity, indent=1).encode())
        m.byte_ops.append(op)
        m.mutations.append(f"bytes: {what}")
    return m


def mutant_seeds(start: int, count: int) -> Iterator[int]:
    """Seeds of a run: ``count`` consecutive integers from ``start``."""
    return iter(range(start, start + count))
