"""Mutations of FBX (and .blend) files written by Blender's exporter, deterministic from a seed.

Structure-level mutations edit the parsed node tree (:mod:`fuzz.fbx_tree`): declared array counts
its data does not hold, poisoned floats and out-of-range indices, damaged zlib streams, broken or
cyclic connections, removed and duplicated nodes, hostile names, nesting deep enough to exhaust
a recursive reader, a changed property type, and texture paths that name a file outside the
source's folder (the canary, a device, a FIFO, a symlink out). Byte-level mutations of the written
file follow (truncation, flipped bytes, a changed version, trailing garbage). .blend seeds (saved
uncompressed) get byte-level damage only: truncated, flipped in a block header, in the SDNA
catalogue or in the data.
"""

from __future__ import annotations

import copy
import random
import struct
import zlib
from functools import cache

import numpy as np

from fuzz import fbx_tree
from fuzz.file_mutant import CANARY_ABS, OUTSIDE_ABS, SRC_ABS, FileMutant, fill
from fuzz.mutate import CANARY_MARKER
from fuzz.seeds import seeds

CANARY_PNG = "canary.png"


def _png() -> bytes:
    """A 2×2 RGB PNG (what an FBX texture would load), the canary marker after its end."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    rows = b"".join(b"\0" + bytes([200, 30, 30] * 2) for _ in range(2))
    head = struct.pack(">IIBBBBB", 2, 2, 8, 2, 0, 0, 0)
    png = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", head)
        + chunk(b"IDAT", zlib.compress(rows))
        + chunk(b"IEND", b"")
    )
    return png + CANARY_MARKER * 4


@cache
def _base(name: str) -> tuple[str, bytes]:
    path = seeds("blend" if name.endswith(".blend") else "fbx")[name]
    return name, path.read_bytes()


def fbx_bases() -> tuple[str, ...]:
    return tuple(seeds("fbx")) + tuple(n for n in seeds("blend") if "plain" in n)


# --- structure-level mutations ---------------------------------------------------------------

MUTATIONS = {}


def mutation(weight: float = 1.0):
    def register(fn):
        MUTATIONS[fn.__name__.removeprefix("m_")] = (fn, weight)
        return fn

    return register


def _arrays(fbx, names: tuple[bytes, ...] | None = None):
    out = []
    for n in fbx.walk():
        for i, (code, v) in enumerate(n.props):
            if isinstance(v, fbx_tree.Array) and (names is None or n.name in names):
                out.append((n, i, code))
    return out


@mutation(2.0)
def m_array_count(rng, fbx, extra):
    n, i, code = rng.choice(_arrays(fbx))
    arr = n.props[i][1]
    new = rng.choice([0, 1, arr.length - 1, arr.length + 1, 2**28, 2**31 - 1, 2**32 - 1])
    arr.length = new
    return f"{n.name.decode()} array declares {new} elements (holds {len(arr.values(code))})"


POISON = [np.nan, np.inf, -np.inf, 1e38, -1e38, 1e-45, 0.0]


@mutation(2.0)
def m_float_values(rng, fbx, extra):
    names = (
        b"Vertices",
        b"Normals",
        b"UV",
        b"Weights",
        b"KeyValueFloat",
        b"Transform",
        b"TransformLink",
        b"Matrix",
    )
    n, i, code = rng.choice(_arrays(fbx, names))
    values = n.props[i][1].values(code)
    if code not in (b"f", b"d") or len(values) == 0:
        return None
    bad = rng.choice(POISON)
    k = rng.randrange(len(values))
    span = rng.choice([1, 1, len(values)])
    values[k : k + span] = bad
    n.props[i][1] = fbx_tree.Array.of(values, code, n.props[i][1].encoding)
    return f"{n.name.decode()}[{k}:{k + span}] → {bad}"


@mutation(2.0)
def m_index_values(rng, fbx, extra):
    names = (b"PolygonVertexIndex", b"Indexes", b"UVIndex", b"Edges", b"NormalsIndex", b"Materials")
    choices = _arrays(fbx, names)
    if not choices:
        return None
    n, i, code = rng.choice(choices)
    values = n.props[i][1].values(code)
    if len(values) == 0:
        return None
    how = rng.choice(["huge", "negative", "no-terminator", "all-terminators"])
    k = rng.randrange(len(values))
    if how == "huge":
        values[k] = rng.choice([2**31 - 1, 10**6, len(values)])
    elif how == "negative":
        values[k] = rng.choice([-(2**31), -2, -(10**6)])
    elif how == "no-terminator":
        values = np.where(values < 0, ~values, values)
    else:
        values = -np.abs(values) - 1
    n.props[i][1] = fbx_tree.Array.of(values, code, n.props[i][1].encoding)
    return f"{n.name.decode()} indices: {how} at {k}"


@mutation(1.0)
def m_array_short(rng, fbx, extra):
    n, i, code = rng.choice(_arrays(fbx))
    arr = n.props[i][1]
    values = arr.values(code)
    keep = rng.randrange(len(values)) if len(values) else 0
    n.props[i][1] = fbx_tree.Array.of(values[:keep], code, arr.encoding)
    return f"{n.name.decode()} array cut to {keep} of {len(values)} elements"


@mutation(1.0)
def m_zlib(rng, fbx, extra):
    choices = [(n, i, c) for n, i, c in _arrays(fbx) if n.props[i][1].encoding == 1 and n.props[i][1].data]
    n, i, _code = rng.choice(choices)
    arr = n.props[i][1]
    how = rng.choice(["flip", "encoding-2", "encoding-0", "bomb"])
    if how == "flip":
        data = bytearray(arr.data)
        data[rng.randrange(len(data))] ^= rng.randrange(1, 256)
        arr.data = bytes(data)
    elif how == "bomb":  # a small stream that inflates to 256 MiB, declared as what it inflates to
        arr.data = zlib.compress(b"\0" * (256 << 20), 9)
        arr.length = (256 << 20) // 4
    else:
        arr.encoding = int(how[-1])
    return f"{n.name.decode()} zlib stream: {how}"


@mutation(1.5)
def m_scalar(rng, fbx, extra):
    props = [(n, i) for n in fbx.walk() for i, (c, _) in enumerate(n.props) if c in (b"I", b"L", b"D", b"F")]
    n, i = rng.choice(props)
    code = n.props[i][0]
    if code in (b"D", b"F"):
        v = rng.choice([np.nan, np.inf, -np.inf, 0.0, 1e300 if code == b"D" else 3e38, -1.0])
    else:
        top = 2**31 - 1 if code == b"I" else 2**63 - 1
        v = rng.choice([0, -1, top, -top - 1, 7])
    n.props[i][1] = float(v) if code in (b"D", b"F") else int(v)
    return f"{n.name.decode()} property {i} ({code.decode()}) → {v}"


P70_NAMES = (
    b"UnitScaleFactor",
    b"UpAxis",
    b"UpAxisSign",
    b"FrontAxis",
    b"CoordAxis",
    b"TimeMode",
    b"CustomFrameRate",
    b"Lcl Translation",
    b"Lcl Rotation",
    b"Lcl Scaling",
    b"PreRotation",
    b"RotationOrder",
    b"LocalStart",
    b"LocalStop",
    b"d|X",
    b"d|Y",
    b"d|Z",
)


@mutation(1.5)
def m_p70(rng, fbx, extra):
    ps = [n for n in fbx.find(b"P") if n.props and n.props[0][1] in P70_NAMES]
    p = rng.choice(ps)
    numeric = [i for i, (c, _) in enumerate(p.props) if c in (b"I", b"L", b"D", b"F") and i >= 4]
    if not numeric:
        return None
    i = rng.choice(numeric)
    code = p.props[i][0]
    if code in (b"D", b"F"):
        v = rng.choice([np.nan, np.inf, 0.0, -1e300 if code == b"D" else -3e38, 1e-300])
        p.props[i][1] = float(v)
    else:
        v = rng.choice([-1, 99, 2**31 - 1, -(2**31)] if code == b"I" else [-1, 2**62, -(2**62)])
        p.props[i][1] = int(v)
    return f"P '{p.props[0][1].decode()}' value {i} → {v}"


@mutation(1.5)
def m_connection(rng, fbx, extra):
    (conns,) = fbx.find(b"Connections") or [None]
    if conns is None or not conns.children:
        return None
    ids = [n.props[0][1] for n in fbx.walk() if n.props and n.props[0][0] == b"L" and n.name != b"C"]
    c = rng.choice(conns.children)
    how = rng.choice(["dangling", "self", "swap", "drop", "duplicate", "cycle"])
    if how == "dangling":
        c.props[rng.choice([1, 2])][1] = rng.choice([123456789, -1, 2**62])
    elif how == "self":
        c.props[2][1] = c.props[1][1]
    elif how == "swap":
        c.props[1][1], c.props[2][1] = c.props[2][1], c.props[1][1]
    elif how == "drop":
        conns.children.remove(c)
    elif how == "duplicate":
        conns.children.append(copy.deepcopy(c))
    else:  # the parent becomes the child's child too
        back = copy.deepcopy(c)
        back.props[1][1], back.props[2][1] = c.props[2][1], c.props[1][1]
        conns.children.append(back)
    return f"connection {c.props[1][1]} → {c.props[2][1]}: {how}" + (f" (of {len(ids)} ids)" if ids else "")


@mutation(1.0)
def m_remove_node(rng, fbx, extra):
    names = [b"Deformer", b"Geometry", b"GlobalSettings", b"Takes", b"Pose", b"AnimationCurve", b"Model"]
    names += [b"Definitions", b"Objects", b"KeyTime", b"Vertices", b"PolygonVertexIndex", b"Weights"]
    name = rng.choice(names)
    for parent in [*fbx.walk(), None]:
        kids = fbx.nodes if parent is None else parent.children
        hits = [k for k in kids if k.name == name]
        if hits:
            kids.remove(rng.choice(hits))
            return f"a {name.decode()} node removed"
    return None


@mutation(0.7)
def m_duplicate_node(rng, fbx, extra):
    objects = fbx.find(b"Objects")
    if not objects or not objects[0].children:
        return None
    kid = rng.choice(objects[0].children)
    objects[0].children.append(copy.deepcopy(kid))
    return f"{kid.name.decode()} object duplicated (same id)"


BAD_NAMES = [
    b"\xff\xfe\xfd",
    b"a\nb\x1b[31mred",
    b"",
    b"x" * 20000,
    b"\x00\x01\x00\x01",
    b"Bone\x00\x01Model\x00\x01Model",
    "\u202eevil\u2028line".encode(),
]


@mutation(1.0)
def m_name(rng, fbx, extra):
    named = [n for n in fbx.walk() if n.name in (b"Model", b"AnimationStack", b"Geometry", b"Deformer")]
    n = rng.choice(named)
    k = next((i for i, (c, _) in enumerate(n.props) if c == b"S"), None)
    if k is None:
        return None
    bad = rng.choice(BAD_NAMES)
    n.props[k][1] = bad + b"\x00\x01" + n.name if rng.random() < 0.5 else bad
    return f"{n.name.decode()} name → {bad[:30]!r}"


@mutation(0.6)
def m_deep(rng, fbx, extra):
    depth = rng.choice([200, 2000, 20000])
    objects = fbx.find(b"Objects")[0]
    inner = fbx_tree.Node(b"Extra", [[b"I", 1]])
    top = inner
    for _ in range(depth):
        top = fbx_tree.Node(b"Extra", [], [top])
    objects.children.append(top)
    return f"a node nested {depth} deep"


@mutation(0.8)
def m_prop_type(rng, fbx, extra):
    n = rng.choice([x for x in fbx.walk() if x.props])
    i = rng.randrange(len(n.props))
    code = n.props[i][0]
    new = rng.choice([b"I", b"D", b"S", b"R", b"L"])
    n.props[i] = [new, {b"I": 7, b"D": 0.5, b"S": b"text", b"R": b"\x00\x01", b"L": 42}[new]]
    return f"{n.name.decode()} property {i}: {code.decode()} → {new.decode()}"


HOSTILE_PATHS = [
    CANARY_ABS,
    f"../outside/{CANARY_PNG}",
    f"{SRC_ABS}/../outside/{CANARY_PNG}",
    CANARY_PNG,  # relative: resolved against the working directory (outside/) by a careless reader
    "file://" + CANARY_ABS,
    "/dev/zero",
    "/proc/self/environ",
    "fifo.png",
    "link.png",
    "folder.png",
    "%2e%2e/outside/" + CANARY_PNG,
    OUTSIDE_ABS,
]


@mutation(5.0)
def m_texture_path(rng, fbx, extra):
    holders = [n for n in fbx.walk() if n.name in (b"Video", b"Texture")]
    if not holders:
        return None
    path = rng.choice(HOSTILE_PATHS)
    if path == "fifo.png":
        extra["fifo.png"] = ("fifo",)
    elif path == "link.png":
        extra["link.png"] = ("symlink", CANARY_ABS)
    elif path == "folder.png":
        extra["folder.png"] = None
    fields = rng.choice([(b"Filename", b"FileName", b"RelativeFilename"), (b"RelativeFilename",)])
    for h in holders:
        for c in h.children:
            if c.name in fields:
                c.props[0][1] = path.encode()
    return f"texture paths ({', '.join(f.decode() for f in fields)}) → {path}"


@mutation(0.5)
def m_embedded_content(rng, fbx, extra):
    videos = fbx.find(b"Video")
    if not videos:
        return None
    data = rng.choice([b"\x89PNG\r\n\x1a\n" + b"\xff" * 64, b"", b"\0" * 100000, CANARY_MARKER])
    videos[0].children.append(fbx_tree.Node(b"Content", [[b"R", data]]))
    return f"Video embeds {len(data)} bytes of damaged image"


@mutation(1.0)
def m_key_times(rng, fbx, extra):
    arrays = _arrays(fbx, (b"KeyTime",))
    n, i, code = rng.choice(arrays)
    values = n.props[i][1].values(code)
    how = rng.choice(["reversed", "huge", "negative", "constant"])
    if how == "reversed":
        values = values[::-1].copy()
    elif how == "huge":
        values[-1] = 2**62
    elif how == "negative":
        values[0] = -(2**62)
    else:
        values[:] = values[0] if len(values) else 0
    n.props[i][1] = fbx_tree.Array.of(values, code, n.props[i][1].encoding)
    return f"KeyTime {how}"


def _copy(fbx: fbx_tree.Fbx) -> fbx_tree.Fbx:
    """A deep copy that does not recurse (a mutant nests nodes 20,000 deep)."""
    made: dict[int, fbx_tree.Node] = {}
    for n in fbx.walk():
        made[id(n)] = fbx_tree.Node(n.name, [list(p) for p in n.props], [], n.block)
    for n in fbx.walk():
        made[id(n)].children = [made[id(c)] for c in n.children]
    return fbx_tree.Fbx(fbx.version, [made[id(n)] for n in fbx.nodes], fbx.footer)


# --- byte-level mutations of the written file ---------------------------------------------------


def fbx_byte_op(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    kind = rng.choice(["truncate", "truncate", "flip", "flips", "version", "garbage", "zero-run"])
    if kind == "truncate":
        f = rng.choice([rng.random(), rng.random() * 0.01, 0.999])
        return data[: int(len(data) * f)], f"truncated to {f:.4f} of its length"
    if kind in ("flip", "flips"):
        d = bytearray(data)
        n = 1 if kind == "flip" else rng.randrange(2, 40)
        for _ in range(n):
            d[rng.randrange(27, len(d))] ^= rng.randrange(1, 256)
        return bytes(d), f"{n} bytes flipped"
    if kind == "version":
        v = rng.choice([6100, 7099, 7500, 0, 2**31])
        return data[:23] + struct.pack("<I", v) + data[27:], f"header version → {v}"
    if kind == "garbage":
        return data + bytes(rng.randrange(256) for _ in range(64)), "trailing garbage"
    at, n = rng.randrange(27, len(data)), rng.choice([4, 13, 100])
    return data[:at] + b"\0" * n + data[at + n :], f"{n} bytes zeroed at {at}"


def blend_byte_op(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    kind = rng.choice(["truncate", "flip", "flips", "bhead", "sdna", "endb"])
    d = bytearray(data)
    if kind == "truncate":
        f = rng.choice([rng.random(), 0.999, 0.0001])
        return data[: int(len(data) * f)], f"truncated to {f:.4f} of its length"
    if kind in ("flip", "flips"):
        n = 1 if kind == "flip" else rng.randrange(2, 60)
        for _ in range(n):
            d[rng.randrange(24, len(d))] ^= rng.randrange(1, 256)
        return bytes(d), f"{n} bytes flipped"
    if kind == "sdna":
        at = data.find(b"DNA1")
        if at < 0:
            return data[:-7], "no SDNA found; cut 7 bytes"
        span = min(len(data) - at - 8, 20000)
        for _ in range(rng.randrange(1, 8)):
            d[at + 8 + rng.randrange(max(1, span))] ^= rng.randrange(1, 256)
        return bytes(d), "bytes of the SDNA catalogue flipped"
    if kind == "endb":
        return data.replace(b"ENDB", b"ENDX"), "ENDB marker removed"
    # a block header's length or count → huge
    codes = [data.find(c, 24) for c in (b"OB\0\0", b"ME\0\0", b"AR\0\0", b"AC\0\0", b"DATA")]
    codes = [c for c in codes if c > 0]
    if not codes:
        return data, "no block header found"
    at = rng.choice(codes)
    field = rng.choice([4, 8])
    value = rng.choice([0xFFFFFFFF, 0x7FFFFFFF, 0, 1 << 30])
    d[at + field : at + field + 4] = struct.pack("<I", value)
    return bytes(d), f"block header at {at}: field +{field} → {value:#x}"


# --- drawing a mutant -----------------------------------------------------------------------


def make_fbx_mutant(seed: int, bases: tuple[str, ...] | None = None) -> FileMutant:
    """The FBX-family mutant of ``seed``: the same seed gives the same mutant, in any process."""
    rng = random.Random(seed)
    base = rng.choice(sorted(bases or fbx_bases()))
    name, data = _base(base)
    outside = {CANARY_PNG: _png()}
    m = FileMutant(seed, base, "mutant" + name[name.rindex(".") :], {}, outside, "fbx")
    if base.endswith(".blend"):
        out, what = blend_byte_op(rng, data)
        m.mutations.append(f"bytes: {what}")
        m.files[m.entry] = out
        return m
    fbx = fbx_tree.parse(data)
    extra: dict = {}
    count = rng.choices([1, 2, 3], weights=[0.6, 0.25, 0.15])[0]
    byte_level = rng.random() < 0.25
    names = sorted(MUTATIONS)
    for _ in range(count if not byte_level else max(0, count - 1)):
        for _attempt in range(20):
            key = rng.choices(names, weights=[MUTATIONS[n][1] for n in names])[0]
            try:
                what = MUTATIONS[key][0](rng, fbx, extra)
            except (IndexError, ValueError, KeyError, AttributeError, TypeError, zlib.error):
                what = None
            if what:
                m.mutations.append(f"{key}: {what}")
                break
    op = None
    if byte_level:
        op = rng.getrandbits(32)

    def render(subs: dict[str, str], fbx=fbx, op=op) -> bytes:
        tree = _copy(fbx)
        for n in tree.walk():
            for p in n.props:
                if p[0] == b"S":
                    p[1] = fill(p[1], subs)
        out = fbx_tree.write(tree)
        if op is not None:
            out, _ = fbx_byte_op(random.Random(op), out)
        return out

    if byte_level:
        _, what = fbx_byte_op(random.Random(op), fbx_tree.write(fbx))
        m.mutations.append(f"bytes: {what}")
    m.files[m.entry] = render
    m.files.update(extra)
    return m
