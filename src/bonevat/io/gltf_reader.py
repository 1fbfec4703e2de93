"""Read a skinned, animated glTF 2.0 file (.glb or .gltf) into a :class:`~bonevat.model.Scene`.

pygltflib parses the container; this module turns accessors into arrays and the document into the
model, and rejects what cannot be baked with an :class:`~bonevat.errors.InputError`.
"""

from __future__ import annotations

import base64
import hashlib
import warnings
from pathlib import Path

import numpy as np

from bonevat.anim.transforms import compose_trs, decompose_trs
from bonevat.errors import InputError
from bonevat.io.gltf_accessors import AccessorError, read_accessor
from bonevat.model import TRS_PATHS, Channel, Clip, Mesh, Node, Primitive, Scene, Skin

#: Extensions that change how geometry or animation must be read; bonevat cannot read them.
UNREADABLE_EXTENSIONS = {
    "KHR_draco_mesh_compression": "decompress it first, e.g. `gltf-transform copy in.glb out.glb`",
    "EXT_meshopt_compression": "decompress it first, e.g. `gltf-transform copy in.glb out.glb`",
    "KHR_mesh_quantization": None,  # readable: quantized attributes are ordinary accessors
}


class GltfMaterials:
    """Materials, textures, samplers and images of the source, carried through to the output."""

    def __init__(self, gltf, image_bytes: list[tuple[bytes, str | None]]):
        self.materials = list(gltf.materials or [])
        self.textures = list(gltf.textures or [])
        self.samplers = list(gltf.samplers or [])
        self.images = list(gltf.images or [])
        self.image_bytes = image_bytes
        # Extensions of materials and textures travel with them; mesh- and scene-level ones do not.
        self.extensions_used = [
            e
            for e in (gltf.extensionsUsed or [])
            if e.startswith(("KHR_materials", "KHR_texture", "EXT_texture")) and e != "KHR_materials_variants"
        ]


def _load_container(path: Path):
    import pygltflib

    if not path.exists():
        raise InputError(path, "file not found")
    if path.suffix.lower() not in (".glb", ".gltf"):
        raise InputError(path, f"unsupported file type '{path.suffix}'", "bonevat reads .glb and .gltf")
    raw = path.read_bytes()
    if path.suffix.lower() == ".glb" and raw[:4] != b"glTF":
        raise InputError(path, "not a GLB file (missing 'glTF' magic)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gltf = pygltflib.GLTF2().load(str(path))
    except Exception as exc:  # pygltflib raises many kinds on malformed files
        raise InputError(path, f"cannot parse glTF: {exc.__class__.__name__}: {exc}") from None
    if gltf is None:
        raise InputError(path, "cannot parse glTF")
    version = getattr(gltf.asset, "version", None) if gltf.asset else None
    if not version or not str(version).startswith("2."):
        raise InputError(path, f"glTF version {version!r} is not 2.x")
    return gltf, raw


class _Buffers:
    """Buffer and buffer-view bytes for GLB, data URIs and external files."""

    def __init__(self, gltf, path: Path):
        self.gltf = gltf
        self.path = path
        self._cache: dict[int, bytes] = {}

    def buffer(self, i: int) -> bytes:
        if i in self._cache:
            return self._cache[i]
        buf = self.gltf.buffers[i]
        uri = buf.uri
        if uri is None:
            data = self.gltf.binary_blob() or b""
        elif uri.startswith("data:"):
            try:
                data = base64.b64decode(uri.split(",", 1)[1])
            except Exception:
                raise InputError(self.path, f"buffer {i} has a malformed data URI") from None
        else:
            from urllib.parse import unquote

            ext = self.path.parent / unquote(uri)
            if not ext.exists():
                raise InputError(self.path, f"buffer {i} refers to '{uri}', which does not exist")
            data = ext.read_bytes()
        if len(data) < buf.byteLength:
            raise InputError(self.path, f"buffer {i} holds {len(data)} bytes, declares {buf.byteLength}")
        self._cache[i] = data
        return data

    def view(self, i: int) -> tuple[bytes, int | None]:
        bv = self.gltf.bufferViews[i]
        data = self.buffer(bv.buffer)
        start = bv.byteOffset or 0
        return memoryview(data)[start : start + bv.byteLength].tobytes(), bv.byteStride


def read_gltf(path: str | Path) -> Scene:
    """Read ``path`` into a Scene. Raises InputError naming the file for anything unreadable."""
    path = Path(path)
    gltf, raw = _load_container(path)
    for ext in gltf.extensionsRequired or []:
        fix = UNREADABLE_EXTENSIONS.get(ext, "")
        if fix is not None:
            raise InputError(path, f"requires extension {ext}, which bonevat cannot read", fix or None)
    buffers = _Buffers(gltf, path)

    def acc(index: int, what: str) -> np.ndarray:
        if index is None or not 0 <= index < len(gltf.accessors or []):
            raise InputError(path, f"{what} refers to accessor {index}, which does not exist")
        try:
            return read_accessor(gltf, index, buffers.view)
        except (AccessorError, IndexError, ValueError) as exc:
            raise InputError(path, f"{what}: accessor {index} is malformed ({exc})") from None

    nodes = _read_nodes(gltf, path)
    meshes = [_read_mesh(m, i, acc, path) for i, m in enumerate(gltf.meshes or [])]
    skins = []
    for i, s in enumerate(gltf.skins or []):
        joints = np.asarray(s.joints or [], dtype=np.int64)
        if len(joints) == 0 or joints.min() < 0 or joints.max() >= len(nodes):
            raise InputError(path, f"skin {i} has joints outside the node list")
        if s.inverseBindMatrices is None:
            ibm = np.repeat(np.eye(4)[None], len(joints), axis=0)
        else:
            flat = acc(s.inverseBindMatrices, f"skin {i} inverseBindMatrices")
            if flat.shape != (len(joints), 16):
                raise InputError(
                    path, f"skin {i} has {len(flat)} inverse bind matrices for {len(joints)} joints"
                )
            ibm = flat.reshape(-1, 4, 4).transpose(0, 2, 1)  # glTF stores columns
        skins.append(Skin(s.name or f"skin{i}", joints, ibm))
    for n in nodes:
        if n.mesh is not None and not 0 <= n.mesh < len(meshes):
            raise InputError(path, f"node '{n.name}' refers to mesh {n.mesh}, which does not exist")
        if n.skin is not None and not 0 <= n.skin < len(skins):
            raise InputError(path, f"node '{n.name}' refers to skin {n.skin}, which does not exist")
    clips, notes = _read_animations(gltf, nodes, acc, path)

    scene_index = gltf.scene if gltf.scene is not None else 0
    if gltf.scenes:
        if not 0 <= scene_index < len(gltf.scenes):
            raise InputError(path, f"default scene {scene_index} does not exist")
        roots = list(gltf.scenes[scene_index].nodes or [])
    else:
        roots = [i for i, n in enumerate(nodes) if n.parent < 0]

    images = []
    for i, img in enumerate(gltf.images or []):
        if img.bufferView is not None:
            images.append((buffers.view(img.bufferView)[0], img.mimeType))
        elif img.uri and img.uri.startswith("data:"):
            head, _, body = img.uri.partition(",")
            images.append((base64.b64decode(body), head[5:].split(";")[0] or None))
        elif img.uri:
            from urllib.parse import unquote

            f = path.parent / unquote(img.uri)
            if not f.exists():
                raise InputError(path, f"image {i} refers to '{img.uri}', which does not exist")
            images.append((f.read_bytes(), img.mimeType))
        else:
            images.append((b"", img.mimeType))
    for m in meshes:
        for p in m.primitives:
            if p.morph_targets:
                notes.append(f"mesh '{m.name}' has {p.morph_targets} morph targets, which are not baked")
                break
    return Scene(
        path=str(path),
        sha256=hashlib.sha256(raw).hexdigest(),
        nodes=nodes,
        meshes=meshes,
        skins=skins,
        clips=clips,
        roots=roots,
        materials=GltfMaterials(gltf, images),
        notes=notes,
    )


def _read_nodes(gltf, path: Path) -> list[Node]:
    nodes = []
    for i, n in enumerate(gltf.nodes or []):
        if n.matrix is not None:
            m = np.asarray(n.matrix, dtype=np.float64).reshape(4, 4).T
            t, r, s = decompose_trs(m)
        else:
            t = np.asarray(n.translation if n.translation is not None else [0, 0, 0], np.float64)
            r = np.asarray(n.rotation if n.rotation is not None else [0, 0, 0, 1], np.float64)
            s = np.asarray(n.scale if n.scale is not None else [1, 1, 1], np.float64)
            m = compose_trs(t, r, s)
        nodes.append(
            Node(
                n.name or f"node{i}",
                -1,
                m,
                t,
                r,
                s,
                mesh=n.mesh,
                skin=n.skin,
                children=list(n.children or []),
            )
        )
    for i, n in enumerate(nodes):
        for c in n.children:
            if not 0 <= c < len(nodes) or nodes[c].parent >= 0 or c == i:
                raise InputError(path, f"node '{n.name}' has an invalid child {c} (a node has one parent)")
            nodes[c].parent = i
    # A cycle leaves nodes unreachable from any root.
    seen, stack = set(), [i for i, n in enumerate(nodes) if n.parent < 0]
    while stack:
        i = stack.pop()
        seen.add(i)
        stack.extend(nodes[i].children)
    if len(seen) != len(nodes):
        raise InputError(path, "the node hierarchy has a cycle")
    return nodes


def _read_mesh(mesh, index: int, acc, path: Path) -> Mesh:
    name = mesh.name or f"mesh{index}"
    prims = []
    for pi, p in enumerate(mesh.primitives):
        a = p.attributes
        what = f"mesh '{name}' primitive {pi}"
        if a.POSITION is None:
            raise InputError(path, f"{what} has no POSITION")
        pos = acc(a.POSITION, f"{what} POSITION")
        extra = {k: v for k, v in vars(a).items() if v is not None}
        joints, weights = [], []
        for n in range(0, 16):
            j, w = extra.get(f"JOINTS_{n}"), extra.get(f"WEIGHTS_{n}")
            if j is None and w is None:
                break
            if j is None or w is None:
                raise InputError(path, f"{what} has JOINTS_{n} or WEIGHTS_{n} without the other")
            joints.append(acc(j, f"{what} JOINTS_{n}").astype(np.int64))
            weights.append(acc(w, f"{what} WEIGHTS_{n}").astype(np.float64))
        kept = {"POSITION", "NORMAL", "TANGENT", "TEXCOORD_0"}
        dropped = sorted(k for k in extra if k not in kept and not k.startswith(("JOINTS_", "WEIGHTS_")))
        prims.append(
            Primitive(
                positions=pos,
                normals=acc(a.NORMAL, f"{what} NORMAL") if a.NORMAL is not None else None,
                tangents=acc(a.TANGENT, f"{what} TANGENT") if a.TANGENT is not None else None,
                uv0=acc(a.TEXCOORD_0, f"{what} TEXCOORD_0") if a.TEXCOORD_0 is not None else None,
                joints=np.concatenate(joints, axis=1) if joints else None,
                weights=np.concatenate(weights, axis=1) if weights else None,
                indices=acc(p.indices, f"{what} indices")[:, 0].astype(np.uint32)
                if p.indices is not None
                else None,
                mode=4 if p.mode is None else p.mode,
                material=p.material,
                morph_targets=len(p.targets or []),
                dropped_attributes=dropped,
            )
        )
    return Mesh(name, prims)


def _read_animations(gltf, nodes: list[Node], acc, path: Path) -> tuple[list[Clip], list[str]]:
    clips, notes = [], []
    widths = {"translation": 3, "rotation": 4, "scale": 3}
    for ai, anim in enumerate(gltf.animations or []):
        name = anim.name or f"clip{ai}"
        channels, morph_channels = [], 0
        for ci, ch in enumerate(anim.channels):
            target = ch.target
            if target.path not in TRS_PATHS:
                morph_channels += target.path == "weights"
                continue
            if target.node is None or not 0 <= target.node < len(nodes):
                continue
            sampler = anim.samplers[ch.sampler]
            interp = sampler.interpolation or "LINEAR"
            if interp not in ("STEP", "LINEAR", "CUBICSPLINE"):
                raise InputError(path, f"clip '{name}' channel {ci} has interpolation '{interp}'")
            times = acc(sampler.input, f"clip '{name}' channel {ci} input")[:, 0]
            values = acc(sampler.output, f"clip '{name}' channel {ci} output")
            width = widths[target.path]
            if values.shape[1] != width:
                raise InputError(
                    path, f"clip '{name}' channel {ci} has {values.shape[1]}-wide values for {target.path}"
                )
            if len(times) == 0:
                continue
            if np.any(np.diff(times) <= 0) or not np.all(np.isfinite(times)):
                raise InputError(path, f"clip '{name}' channel {ci} has keyframe times that do not increase")
            per_key = 3 if interp == "CUBICSPLINE" else 1
            if len(values) != per_key * len(times):
                raise InputError(
                    path, f"clip '{name}' channel {ci} has {len(values)} values for {len(times)} keys"
                )
            if not np.all(np.isfinite(values)):
                raise InputError(path, f"clip '{name}' channel {ci} has non-finite values")
            if per_key == 3:
                values = values.reshape(len(times), 3, width)
            channels.append(Channel(target.node, target.path, interp, times, values))
        if morph_channels:
            notes.append(f"clip '{name}' animates morph weights on {morph_channels} channels, not baked")
        if channels:
            start = min(float(c.times[0]) for c in channels)
            end = max(float(c.times[-1]) for c in channels)
            clips.append(Clip(name, channels, start, end))
    return clips, notes
