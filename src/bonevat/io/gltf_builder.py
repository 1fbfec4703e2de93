"""Build glTF documents in code: the procedural demo and the tests' synthetic rigs use it.

It writes whatever it is told (normalized integers, sparse accessors, matrix nodes, any
JOINTS_n count), so tests can also build the malformed files the reader must reject.
"""

from __future__ import annotations

import base64
import json
import struct

import numpy as np

COMPONENT_TYPES = {
    np.dtype(np.int8): 5120,
    np.dtype(np.uint8): 5121,
    np.dtype(np.int16): 5122,
    np.dtype(np.uint16): 5123,
    np.dtype(np.uint32): 5125,
    np.dtype(np.float32): 5126,
}
TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


class GltfBuilder:
    """A glTF 2.0 document under construction: ``doc`` is its JSON, ``blob`` its one buffer."""

    def __init__(self) -> None:
        self.doc: dict = {
            "asset": {"version": "2.0", "generator": "bonevat builder"},
            "scene": 0,
            "scenes": [{"nodes": []}],
            "nodes": [],
            "meshes": [],
            "accessors": [],
            "bufferViews": [],
            "buffers": [],
        }
        self.blob = bytearray()

    def _view(self, data: bytes, target: int | None = None) -> int:
        self.blob += b"\0" * ((-len(self.blob)) % 4)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if target:
            view["target"] = target
        self.blob += data
        self.doc["bufferViews"].append(view)
        return len(self.doc["bufferViews"]) - 1

    def accessor(
        self,
        array,
        dtype=np.float32,
        normalized: bool = False,
        bounds: bool = False,
        target: int | None = None,
        sparse: dict | None = None,
        mat4: bool = False,
        count: int | None = None,
    ) -> int:
        """Add ``array`` (count, width) as an accessor of ``dtype``; returns its index.

        normalized : integers stand for [0, 1] (or [-1, 1]) per the glTF spec; the caller passes
        the already-scaled integers. sparse : {"indices": (n,), "values": (n, width)} replaces
        those elements; with ``array`` None the base is all zeros (no buffer view) of ``count``.
        mat4 : (count, 4, 4) row-major matrices, stored column-major as glTF requires.
        """
        if mat4:
            array = np.asarray(array, dtype=np.float64).transpose(0, 2, 1).reshape(-1, 16)
        if array is None:
            a = np.zeros((0, *np.shape(sparse["values"])[1:]), dtype=dtype)
        else:
            a = np.ascontiguousarray(np.asarray(array).astype(dtype))
            count = len(a)
        width = 1 if a.ndim == 1 else a.shape[1]
        acc = {"componentType": COMPONENT_TYPES[np.dtype(dtype)], "count": count, "type": TYPES[width]}
        if a.size:
            acc["bufferView"] = self._view(a.tobytes(), target)
        if normalized:
            acc["normalized"] = True
        if bounds and a.size:
            acc["min"] = np.atleast_1d(a.min(axis=0)).astype(float).tolist()
            acc["max"] = np.atleast_1d(a.max(axis=0)).astype(float).tolist()
        if sparse:
            idx = np.asarray(sparse["indices"], dtype=np.uint32)
            vals = np.ascontiguousarray(np.asarray(sparse["values"]).astype(dtype))
            acc["sparse"] = {
                "count": len(idx),
                "indices": {"bufferView": self._view(idx.tobytes()), "componentType": 5125},
                "values": {"bufferView": self._view(vals.tobytes())},
            }
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def node(self, name: str, parent: int | None = None, **fields) -> int:
        """Add a node; fields are glTF node properties (translation, rotation, matrix, mesh, ...)."""
        node = {"name": name}
        for k, v in fields.items():
            node[k] = (
                np.asarray(v, dtype=float).ravel().tolist()
                if k in ("translation", "rotation", "scale", "matrix")
                else v
            )
        self.doc["nodes"].append(node)
        index = len(self.doc["nodes"]) - 1
        if parent is None:
            self.doc["scenes"][0]["nodes"].append(index)
        else:
            self.doc["nodes"][parent].setdefault("children", []).append(index)
        return index

    def mesh(self, name: str, primitives: list[dict]) -> int:
        self.doc["meshes"].append({"name": name, "primitives": primitives})
        return len(self.doc["meshes"]) - 1

    def skin(self, joints: list[int], inverse_binds: np.ndarray | None, name: str = "skin") -> int:
        skin: dict = {"name": name, "joints": list(joints)}
        if inverse_binds is not None:
            skin["inverseBindMatrices"] = self.accessor(inverse_binds, mat4=True)
        self.doc.setdefault("skins", []).append(skin)
        return len(self.doc["skins"]) - 1

    def animation(
        self,
        name: str,
        channels: list[tuple[int, str, str, np.ndarray, np.ndarray]],
        output_dtype=np.float32,
        normalized: bool = False,
    ) -> int:
        """channels : (node, path, interpolation, times (K,), values (K·n, C)) each."""
        anim: dict = {"name": name, "channels": [], "samplers": []}
        for node, path, interp, times, values in channels:
            t = self.accessor(np.asarray(times, dtype=np.float32), bounds=True)
            v = self.accessor(values, dtype=output_dtype, normalized=normalized)
            anim["samplers"].append({"input": t, "output": v, "interpolation": interp})
            anim["channels"].append(
                {"sampler": len(anim["samplers"]) - 1, "target": {"node": node, "path": path}}
            )
        self.doc.setdefault("animations", []).append(anim)
        return len(self.doc["animations"]) - 1

    def _finish(self) -> dict:
        doc = json.loads(json.dumps(self.doc))
        doc["buffers"] = [{"byteLength": len(self.blob)}] if self.blob else []
        for key in ("meshes", "accessors", "bufferViews", "buffers"):
            if not doc[key]:
                del doc[key]
        return doc

    def glb(self) -> bytes:
        """The document as GLB bytes."""
        doc = self._finish()
        js = json.dumps(doc, separators=(",", ":")).encode()
        js += b" " * ((-len(js)) % 4)
        bin_ = bytes(self.blob) + b"\0" * ((-len(self.blob)) % 4)
        chunks = struct.pack("<II", len(js), 0x4E4F534A) + js
        if self.blob:
            chunks += struct.pack("<II", len(bin_), 0x004E4942) + bin_
        return struct.pack("<III", 0x46546C67, 2, 12 + len(chunks)) + chunks

    def gltf(self, external: str | None = None) -> tuple[str, bytes]:
        """The document as .gltf JSON text, with the buffer as a data URI or, given a file name,
        external (returns the JSON and the bytes to write beside it)."""
        doc = self._finish()
        if doc.get("buffers"):
            if external:
                doc["buffers"][0]["uri"] = external
            else:
                doc["buffers"][0]["uri"] = (
                    "data:application/octet-stream;base64," + base64.b64encode(bytes(self.blob)).decode()
                )
        return json.dumps(doc, indent=1), bytes(self.blob)
