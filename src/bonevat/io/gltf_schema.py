"""The part of the glTF 2.0 JSON schema that bonevat reads, checked before any of it is used.

Every property bonevat (or the GLB it writes back) touches is declared once in :data:`SCHEMA` with
its JSON type, its range and, for an index, the array it points into. :func:`check_document` walks
a parsed document against it and raises :class:`SchemaError` with the JSON path of the first
problem (``accessors[3].count``), so that no later stage sees a string where a count belongs, an
index past its array, or a NaN in a node's matrix. Properties the table does not name are left
alone: bonevat neither reads nor writes them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

#: glTF's componentType and type enums.
COMPONENT_TYPES = (5120, 5121, 5122, 5123, 5125, 5126)
ACCESSOR_TYPES = ("SCALAR", "VEC2", "VEC3", "VEC4", "MAT2", "MAT3", "MAT4")
#: Largest integer a count, offset or length may hold: far past any real file, small enough that
#: products of two of them stay exact in float64 and in numpy's int64.
MAX_INT = 2**40


class SchemaError(ValueError):
    """A property of the document that breaks the schema: ``where`` is its JSON path."""

    def __init__(self, where: str, problem: str):
        self.where = where
        self.problem = problem
        super().__init__(f"{where} {problem}")


Check = Callable[[object, str, dict], None]


def _fail(where: str, problem: str):
    raise SchemaError(where or "the document", problem)


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def integer(lo: int = 0, hi: int = MAX_INT) -> Check:
    def check(v, where, doc):
        if isinstance(v, bool) or not isinstance(v, int | float) or v != v or v % 1 or not lo <= v <= hi:
            _fail(where, f"is {_show(v)}, not an integer in {lo}..{hi}")

    return check


def number(finite_max: float = 1e30) -> Check:
    """A finite JSON number, at most ``finite_max`` in size (beyond, products overflow float64)."""

    def check(v, where, doc):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            _fail(where, f"is {_show(v)}, not a finite number")
        if abs(v) > finite_max:
            _fail(where, f"is {v:g}, beyond ±{finite_max:g}")

    return check


def string(choices: tuple[str, ...] | None = None) -> Check:
    def check(v, where, doc):
        if not isinstance(v, str):
            _fail(where, f"is {_show(v)}, not a string")
        if choices is not None and v not in choices:
            _fail(where, f"is {_show(v)}, not one of {', '.join(choices)}")

    return check


def boolean(v, where, doc):
    if not isinstance(v, bool):
        _fail(where, f"is {_show(v)}, not true or false")


def index(array: str) -> Check:
    """An index into the top-level array ``array`` (``nodes``, ``accessors``, ...)."""

    def check(v, where, doc):
        target = doc.get(array, [])
        if not isinstance(target, list):
            _fail(array, f"is {_show(target)}, not an array")
        size = len(target)
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < size:
            _fail(where, f"is {_show(v)}, not an index into {array} (which has {size})")

    return check


def array(item: Check, length: int | None = None, min_length: int = 0, unique: bool = False) -> Check:
    def check(v, where, doc):
        if not isinstance(v, list):
            _fail(where, f"is {_show(v)}, not an array")
        if length is not None and len(v) != length:
            _fail(where, f"has {len(v)} elements, not {length}")
        if len(v) < min_length:
            _fail(where, f"has {len(v)} elements, fewer than {min_length}")
        for i, x in enumerate(v):
            item(x, f"{where}[{i}]", doc)
        if unique and len(set(map(repr, v))) != len(v):
            _fail(where, "lists an element twice")

    return check


@dataclass(frozen=True)
class Obj:
    """A JSON object with declared properties; ``required`` must be present."""

    fields: dict[str, Check]
    required: tuple[str, ...] = ()

    def __call__(self, v, where, doc):
        if not isinstance(v, dict):
            _fail(where, f"is {_show(v)}, not an object")
        for key in self.required:
            if v.get(key) is None:
                _fail(where, f"has no '{key}'")
        for key, check in self.fields.items():
            if key in v and v[key] is None:
                del v[key]  # JSON null where a value belongs: read as absent, as pygltflib does
            if key in v:
                check(v[key], _join(where, key), doc)


def mapping(value: Check) -> Check:
    """An object whose every property holds ``value`` (a primitive's attributes)."""

    def check(v, where, doc):
        if not isinstance(v, dict):
            _fail(where, f"is {_show(v)}, not an object")
        for key, x in v.items():
            value(x, _join(where, key), doc)

    return check


def _show(v) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


NAME = string()
TEXTURE_INFO = Obj({"index": index("textures"), "texCoord": integer(0, 31), "scale": number(),
                    "strength": number()}, ("index",))  # fmt: skip
FACTOR = number(1e6)

SCHEMA = Obj(
    {
        "asset": Obj({"version": string(), "minVersion": string()}, ("version",)),
        "scene": index("scenes"),
        "extensionsUsed": array(string()),
        "extensionsRequired": array(string()),
        "scenes": array(Obj({"nodes": array(index("nodes"), unique=True), "name": NAME})),
        "nodes": array(
            Obj(
                {
                    "name": NAME,
                    "children": array(index("nodes"), unique=True),
                    "mesh": index("meshes"),
                    "skin": index("skins"),
                    "camera": integer(),
                    "matrix": array(number(), 16),
                    "translation": array(number(), 3),
                    "rotation": array(number(), 4),
                    "scale": array(number(), 3),
                    "weights": array(number(float("inf"))),
                }
            )
        ),
        "meshes": array(
            Obj(
                {
                    "name": NAME,
                    "weights": array(number(float("inf"))),
                    "primitives": array(
                        Obj(
                            {
                                "attributes": mapping(index("accessors")),
                                "indices": index("accessors"),
                                "material": index("materials"),
                                "mode": integer(0, 6),
                                "targets": array(mapping(index("accessors"))),
                            },
                            ("attributes",),
                        ),
                        min_length=1,
                    ),
                },
                ("primitives",),
            )
        ),
        "skins": array(
            Obj(
                {
                    "name": NAME,
                    "joints": array(index("nodes"), min_length=1, unique=True),
                    "inverseBindMatrices": index("accessors"),
                    "skeleton": index("nodes"),
                },
                ("joints",),
            )
        ),
        "animations": array(
            Obj(
                {
                    "name": NAME,
                    "samplers": array(
                        Obj(
                            {
                                "input": index("accessors"),
                                "output": index("accessors"),
                                "interpolation": string(("LINEAR", "STEP", "CUBICSPLINE")),
                            },
                            ("input", "output"),
                        )
                    ),
                    "channels": array(
                        Obj(
                            {
                                "sampler": integer(),
                                "target": Obj(
                                    {"node": index("nodes"), "path": string()},
                                    ("path",),
                                ),
                            },
                            ("sampler", "target"),
                        )
                    ),
                },
                ("samplers", "channels"),
            )
        ),
        "accessors": array(
            Obj(
                {
                    "name": NAME,
                    "bufferView": index("bufferViews"),
                    "byteOffset": integer(),
                    "componentType": integer(5120, 5126),
                    "normalized": boolean,
                    "count": integer(1),
                    "type": string(ACCESSOR_TYPES),
                    "min": array(number(float("inf"))),
                    "max": array(number(float("inf"))),
                    "sparse": Obj(
                        {
                            "count": integer(1),
                            "indices": Obj(
                                {
                                    "bufferView": index("bufferViews"),
                                    "byteOffset": integer(),
                                    "componentType": integer(5121, 5125),
                                },
                                ("bufferView", "componentType"),
                            ),
                            "values": Obj(
                                {"bufferView": index("bufferViews"), "byteOffset": integer()},
                                ("bufferView",),
                            ),
                        },
                        ("count", "indices", "values"),
                    ),
                },
                ("componentType", "count", "type"),
            )
        ),
        "bufferViews": array(
            Obj(
                {
                    "name": NAME,
                    "buffer": index("buffers"),
                    "byteOffset": integer(),
                    "byteLength": integer(1),
                    "byteStride": integer(4, 252),
                    "target": integer(),
                },
                ("buffer", "byteLength"),
            )
        ),
        "buffers": array(Obj({"name": NAME, "uri": string(), "byteLength": integer(1)}, ("byteLength",))),
        "images": array(
            Obj({"name": NAME, "uri": string(), "mimeType": string(), "bufferView": index("bufferViews")})
        ),
        "samplers": array(
            Obj(
                {
                    "name": NAME,
                    "magFilter": integer(),
                    "minFilter": integer(),
                    "wrapS": integer(),
                    "wrapT": integer(),
                }
            )
        ),
        "textures": array(Obj({"name": NAME, "sampler": index("samplers"), "source": index("images")})),
        "materials": array(
            Obj(
                {
                    "name": NAME,
                    "pbrMetallicRoughness": Obj(
                        {
                            "baseColorFactor": array(FACTOR, 4),
                            "baseColorTexture": TEXTURE_INFO,
                            "metallicFactor": FACTOR,
                            "roughnessFactor": FACTOR,
                            "metallicRoughnessTexture": TEXTURE_INFO,
                        }
                    ),
                    "normalTexture": TEXTURE_INFO,
                    "occlusionTexture": TEXTURE_INFO,
                    "emissiveTexture": TEXTURE_INFO,
                    "emissiveFactor": array(FACTOR, 3),
                    "alphaMode": string(("OPAQUE", "MASK", "BLEND")),
                    "alphaCutoff": FACTOR,
                    "doubleSided": boolean,
                }
            )
        ),
    },
    ("asset",),
)


def check_document(doc: object) -> None:
    """Raise :class:`SchemaError` for the first property of ``doc`` that breaks :data:`SCHEMA`,
    and for the structural rules the schema alone cannot state (a node with two parents, a
    channel's sampler index within its animation, a componentType outside the enum)."""
    SCHEMA(doc, "", doc)
    for i, acc in enumerate(doc.get("accessors") or []):
        if acc["componentType"] not in COMPONENT_TYPES:
            _fail(f"accessors[{i}].componentType", f"is {acc['componentType']}, not a glTF component type")
    parent: dict[int, int] = {}
    for i, node in enumerate(doc.get("nodes") or []):
        for c in node.get("children") or []:
            if c == i or c in parent:
                _fail(f"nodes[{i}].children", f"names node {c}, which already has a parent (or is itself)")
            parent[c] = i
    for a, anim in enumerate(doc.get("animations") or []):
        for c, ch in enumerate(anim["channels"]):
            if ch["sampler"] >= len(anim["samplers"]):
                _fail(
                    f"animations[{a}].channels[{c}].sampler",
                    f"is {ch['sampler']}, past the animation's samplers",
                )
