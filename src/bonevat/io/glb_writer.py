"""The encoded static meshes as one GLB: no skin, the skin packed into COLOR_0 and TEXCOORD_1/2.

Each source primitive keeps its vertex order, so vertex i of the output is vertex i of the source.
Materials, textures, samplers and images are carried over from the source unchanged.
"""

from __future__ import annotations

import copy

import numpy as np

from bonevat import __version__

ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963
FLOAT, UNSIGNED_BYTE, UNSIGNED_SHORT, UNSIGNED_INT = 5126, 5121, 5123, 5125
TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}


class _Blob:
    """One binary buffer, each array in its own 4-byte-aligned buffer view."""

    def __init__(self, gltf):
        self.gltf = gltf
        self.chunks: list[bytes] = []
        self.size = 0

    def view(self, data: bytes, target: int | None) -> int:
        import pygltflib

        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        self.gltf.bufferViews.append(
            pygltflib.BufferView(buffer=0, byteOffset=self.size, byteLength=len(data), target=target)
        )
        self.chunks.append(data)
        self.size += len(data)
        return len(self.gltf.bufferViews) - 1

    def accessor(
        self, array: np.ndarray, target: int | None, normalized: bool = False, bounds: bool = False
    ) -> int:
        import pygltflib

        a = np.ascontiguousarray(array)
        width = 1 if a.ndim == 1 else a.shape[1]
        ctype = {
            np.float32: FLOAT,
            np.uint8: UNSIGNED_BYTE,
            np.uint16: UNSIGNED_SHORT,
            np.uint32: UNSIGNED_INT,
        }[a.dtype.type]
        acc = pygltflib.Accessor(
            bufferView=self.view(a.tobytes(), target),
            componentType=ctype,
            count=len(a),
            type=TYPES[width],
            normalized=True if normalized else None,
        )
        if bounds and len(a):
            acc.min = [float(x) for x in np.atleast_1d(a.min(axis=0))]
            acc.max = [float(x) for x in np.atleast_1d(a.max(axis=0))]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def encode_glb(meshes, materials, extras: dict | None = None) -> bytes:
    """Encoded meshes (:class:`bonevat.bake.EncodedMesh`) and the source materials → GLB bytes."""
    import pygltflib

    gltf = pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0", generator=f"bonevat {__version__}"),
        scene=0,
        scenes=[pygltflib.Scene(nodes=[])],
    )
    blob = _Blob(gltf)
    for mesh in meshes:
        prims = []
        for p in mesh.primitives:
            attrs = pygltflib.Attributes(
                POSITION=blob.accessor(p.positions, ARRAY_BUFFER, bounds=True),
            )
            if p.normals is not None:
                attrs.NORMAL = blob.accessor(p.normals, ARRAY_BUFFER)
            if p.tangents is not None:
                attrs.TANGENT = blob.accessor(p.tangents, ARRAY_BUFFER)
            # TEXCOORD_1 carries bone indices; glTF requires TEXCOORD_0 before it, so a primitive
            # without UVs gets zeros there.
            uv0 = p.uv0 if p.uv0 is not None else np.zeros((len(p.positions), 2), np.float32)
            attrs.TEXCOORD_0 = blob.accessor(uv0, ARRAY_BUFFER)
            attrs.COLOR_0 = blob.accessor(p.attributes["COLOR_0"], ARRAY_BUFFER, normalized=True)
            attrs.TEXCOORD_1 = blob.accessor(p.attributes["TEXCOORD_1"], ARRAY_BUFFER)
            if "TEXCOORD_2" in p.attributes:
                attrs.TEXCOORD_2 = blob.accessor(p.attributes["TEXCOORD_2"], ARRAY_BUFFER)
            indices = None
            if p.indices is not None:
                indices = blob.accessor(p.indices.astype(np.uint32), ELEMENT_ARRAY_BUFFER)
            prims.append(
                pygltflib.Primitive(attributes=attrs, indices=indices, material=p.material, mode=p.mode)
            )
        gltf.meshes.append(pygltflib.Mesh(name=mesh.name, primitives=prims))
        gltf.nodes.append(pygltflib.Node(name=mesh.name, mesh=len(gltf.meshes) - 1))
        gltf.scenes[0].nodes.append(len(gltf.nodes) - 1)

    if materials is not None:
        gltf.materials = [copy.deepcopy(m) for m in materials.materials]
        gltf.textures = [copy.deepcopy(t) for t in materials.textures]
        gltf.samplers = [copy.deepcopy(s) for s in materials.samplers]
        for img, (data, mime) in zip(materials.images, materials.image_bytes, strict=True):
            gltf.images.append(
                pygltflib.Image(
                    name=img.name,
                    mimeType=mime or _sniff_mime(data),
                    bufferView=blob.view(data, None),
                )
            )
        if materials.extensions_used:
            gltf.extensionsUsed = list(materials.extensions_used)
        if getattr(materials, "extensions_required", None):
            gltf.extensionsRequired = list(materials.extensions_required)
    if extras:
        gltf.asset.extras = extras
    binary = b"".join(blob.chunks)
    gltf.buffers = [pygltflib.Buffer(byteLength=len(binary))]
    gltf.set_binary_blob(binary)
    return b"".join(gltf.save_to_bytes())


def _sniff_mime(data: bytes) -> str:
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    return "image/png"
