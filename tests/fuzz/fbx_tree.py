"""Binary FBX (7.x) as a tree of nodes that can be edited and written back byte for byte.

A node is a name, a list of properties ``(code, value)`` and children. Scalars keep their type
code (``Y C I F D L``), strings and raw data are bytes (``S R``), arrays (``f d l i b c``) are
:class:`Array`: the declared element count, the encoding (0 raw, 1 zlib) and the bytes as stored,
so a mutant can declare a count its data does not hold. :func:`write` lays the tree out again
with every end offset recomputed; the parser is written from the format as Blender's
``io_scene_fbx/parse_fbx.py`` reads it (Blender 5.0: 13-byte node headers below version 7500,
25-byte ones from it, a null record closing every list of children).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

MAGIC = b"Kaydara FBX Binary  \x00\x1a\x00"
SCALARS = {b"Y": "<h", b"C": "<B", b"I": "<i", b"F": "<f", b"D": "<d", b"L": "<q"}
ARRAYS = {b"f": "<f4", b"d": "<f8", b"l": "<i8", b"i": "<i4", b"b": "<u1", b"c": "<u1"}


class NotFbx(ValueError):
    """Bytes that are not a binary FBX this parser follows."""


@dataclass
class Array:
    length: int
    encoding: int
    data: bytes

    def values(self, code: bytes) -> np.ndarray:
        raw = zlib.decompress(self.data) if self.encoding == 1 else self.data
        return np.frombuffer(raw, ARRAYS[code]).copy()

    @classmethod
    def of(cls, values: np.ndarray, code: bytes, encoding: int = 1) -> Array:
        raw = np.ascontiguousarray(values, ARRAYS[code]).tobytes()
        return cls(len(values), encoding, zlib.compress(raw) if encoding == 1 else raw)


@dataclass
class Node:
    name: bytes
    props: list[list] = field(default_factory=list)  # [code, value] pairs
    children: list[Node] = field(default_factory=list)
    #: whether a null record follows the properties although there are no children
    block: bool = False

    def walk(self):
        stack = [self]
        while stack:  # iterative: a mutant nests nodes deeper than Python recurses
            n = stack.pop()
            yield n
            stack.extend(reversed(n.children))

    def find(self, name: bytes) -> list[Node]:
        return [n for n in self.walk() if n.name == name]


@dataclass
class Fbx:
    version: int
    nodes: list[Node]
    footer: bytes

    def walk(self):
        for n in self.nodes:
            yield from n.walk()

    def find(self, name: bytes) -> list[Node]:
        return [n for n in self.walk() if n.name == name]


def _head(version: int) -> tuple[str, int]:
    return ("<QQQB", 25) if version >= 7500 else ("<IIIB", 13)


def parse(data: bytes) -> Fbx:
    if not data.startswith(MAGIC) or len(data) < 27:
        raise NotFbx("no binary FBX header")
    version = struct.unpack_from("<I", data, 23)[0]
    fmt, size = _head(version)

    def node_at(pos: int) -> tuple[Node | None, int]:
        end, count, _plen, nlen = struct.unpack_from(fmt, data, pos)
        pos += size
        if end == 0:
            return None, pos
        node = Node(data[pos : pos + nlen])
        pos += nlen
        for _ in range(count):
            code = data[pos : pos + 1]
            pos += 1
            if code in SCALARS:
                (v,) = struct.unpack_from(SCALARS[code], data, pos)
                pos += struct.calcsize(SCALARS[code])
            elif code in (b"S", b"R"):
                (n,) = struct.unpack_from("<I", data, pos)
                v = data[pos + 4 : pos + 4 + n]
                pos += 4 + n
            elif code in ARRAYS:
                length, enc, clen = struct.unpack_from("<III", data, pos)
                v = Array(length, enc, data[pos + 12 : pos + 12 + clen])
                pos += 12 + clen
            else:
                raise NotFbx(f"unknown property type {code!r}")
            node.props.append([code, v])
        if pos < end:
            node.block = True
            while True:
                child, pos = node_at(pos)
                if child is None:
                    break
                node.children.append(child)
        if pos != end:
            raise NotFbx(f"node {node.name!r} ends at {pos}, not {end}")
        return node, pos

    pos, nodes = 27, []
    while True:
        node, pos = node_at(pos)
        if node is None:
            break
        nodes.append(node)
    return Fbx(version, nodes, data[pos:])


def _props(node: Node) -> bytes:
    out = bytearray()
    for code, v in node.props:
        out += code
        if code in SCALARS:
            out += struct.pack(SCALARS[code], v)
        elif code in (b"S", b"R"):
            out += struct.pack("<I", len(v)) + v
        else:
            out += struct.pack("<III", v.length & 0xFFFFFFFF, v.encoding, len(v.data)) + v.data
    return bytes(out)


def write(fbx: Fbx) -> bytes:
    fmt, size = _head(fbx.version)
    out = bytearray(MAGIC + struct.pack("<I", fbx.version))

    def emit(top: Node) -> None:
        stack: list[tuple[Node, int, int]] = [(top, -1, 0)]  # (node, start, props length)
        while stack:
            node, start, plen = stack.pop()
            if start < 0:  # first visit: header, name, properties, then the children
                start = len(out)
                props = _props(node)
                out.extend(b"\0" * size)
                out.extend(node.name)
                out.extend(props)
                stack.append((node, start, len(props)))
                stack.extend((c, -1, 0) for c in reversed(node.children))
                continue
            if node.children or node.block:
                out.extend(b"\0" * size)
            struct.pack_into(fmt, out, start, len(out), len(node.props), plen, len(node.name))

    for n in fbx.nodes:
        emit(n)
    out.extend(b"\0" * size)
    out.extend(fbx.footer)
    return bytes(out)
