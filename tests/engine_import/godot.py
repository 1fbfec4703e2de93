"""Godot 4's import of a bake, and the rule set that turns its emitted .gdshader into GLSL 4.50 for
lavapipe (Godot itself compiles the shader in tests/test_godot_compile.py; it runs here).

Each step follows Godot's current source (4.x master, the copy stored for these checks; where older
4.x versions differ the version is named; the 4.6 tag itself was not read separately):

- Texture, modules/tinyexr/image_loader_tinyexr.cpp ``ImageLoaderTinyEXR::load_image``: scanline y
  is image row y; a half EXR is read as float32 (``requested_pixel_types = FLOAT``) and every
  channel written back with ``Math::make_half_float`` (core/math/math_funcs.h), which truncates the
  mantissa and stores +0 for every exponent at or below -15: half subnormals become zero
  (:func:`make_half_float`). A float EXR is copied as float32 (RGBAF). Compress > Lossless keeps
  either as it is (editor/import/resource_importer_texture.cpp). "HDR as sRGB" makes the loader
  apply ``Color::to_linear`` first: the destructive case simulated here.
- modules/gltf/gltf_document.cpp ``GLTFDocument::_parse_meshes``, per primitive (one Godot surface):
  vertices no index refers to are dropped, the winding is swapped (k + 1 ↔ k + 2); TEXCOORD_0 → UV,
  TEXCOORD_1 → UV2, TEXCOORD_2 → CUSTOM0 (RG float), COLOR_0 → Color b / 255. The surface is
  compressed (ARRAY_FLAG_COMPRESS_ATTRIBUTES) unless meshes/force_disable_compression is on, the
  primitive has no NORMAL (or no POSITION, or morph targets, or JOINTS), every z is zero within
  CMP_EPSILON (a flat mesh), or some tangent is not perpendicular to its normal (|t·n| > 1e-4).
  ``SurfaceTool::create_from_triangle_arrays`` + ``index()`` then rebuild the vertex array in the
  order the (swapped) triangles first use each vertex, identical vertices fused.
- scene/resources/3d/importer_mesh.cpp, called by the scene importer
  (editor/import/3d/resource_importer_scene.cpp): ``generate_lods`` when LOD generation is on (the
  default), then ``optimize_indices`` always (Godot 4.4 and later: triangles reordered for the
  vertex cache, then vertices reordered by first use, coarse LODs first). Vertex order is therefore
  Godot's, not the GLB's: :attr:`GodotImported.source` says which GLB vertex each Godot vertex
  holds. The cache-optimised triangle order (meshoptimizer) is not reproduced; a seeded shuffle of
  the triangles stands in for it, which is all a comparison by correspondence needs.
  ``generate_lods`` first merges vertices (:func:`lod_merge`): same position, UV and UV2 within
  CMP_EPSILON2, normals within the merge angle, same tangent sign, and, in current master (not in
  the 4.4-era copy read), colours equal within CMP_EPSILON; CUSTOM0 is not compared. A LOD's
  indices name the first vertex of each merged set, so at LOD > 0 a vertex takes that vertex's
  CUSTOM0.
- servers/rendering/rendering_server.cpp ``RenderingServer::_surface_set_data``: COLOR as RGBA8,
  uint8_t(CLAMP(c · 255, 0, 255)) (truncation). Normals and tangents are always 16-bit octahedral:
  uncompressed, ``Vector3::octahedron_encode`` (normal) and ``octahedron_tangent_encode`` (tangent,
  the binormal sign folded into y), each stored as uint16(CLAMP(v · 65535, 0, 65535)); the scene
  shader (scene_forward_clustered.glsl) decodes with ``oct_to_vec3(e · 2 − 1)``
  (:func:`stored_normals`, :func:`stored_tangents`). Compressed, the normal and tangent become an
  axis-angle of the tangent frame (``_get_axis_angle``; the axis octahedral, the angle 16 bits in
  position.w) that the shader turns back with ``axis_angle_to_tbn``
  (:func:`stored_frames_compressed`). Compressed UVs: when any UV
  or UV2 of the surface leaves [0, 1] (negative values included), uv_scale = 2 · max|v| per
  channel and axis, for UV and UV2 alike, and each component is stored as
  uint16(CLAMP((v / scale + 0.5) · 65535)), decoded as (e / 65535 − 0.5) · scale; otherwise as
  uint16(v · 65535), decoded e / 65535. Compressed positions: 16-bit fractions of the surface's
  AABB, decoded as e / 65535 · size + position.
- Playback, ``INSTANCE_CUSTOM``: the Compatibility renderer keeps a MultiMesh's custom data as
  half floats, each channel of the Color through ``Math::make_half_float``
  (drivers/gles3/storage/mesh_storage.cpp ``MeshStorage::multimesh_instance_set_custom_data`` and
  ``multimesh_set_buffer``), unpacked by scene.glsl with ``unpackHalf2x16``
  (:func:`instance_custom`); Forward+ and Mobile keep the float32 Color
  (servers/rendering/renderer_rd/storage_rd/mesh_storage.cpp; scene_forward_clustered.glsl reads
  ``transforms.data[offset]``), which the half path bounds from below.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from engine_import import Imported, Vertices, srgb_to_linear, texture_as_stored

#: core/math/math_defs.h
CMP_EPSILON = 1e-5
CMP_EPSILON2 = CMP_EPSILON * CMP_EPSILON
#: the scene importer's default lods/normal_merge_angle (degrees), resource_importer_scene.cpp
NORMAL_MERGE_ANGLE = 20.0
F = np.float32


# --- the EXR loader ---------------------------------------------------------------------------


def make_half_float(values) -> np.ndarray:
    """``Math::make_half_float`` on float32 values, bit for bit: float16 bits (uint16)."""
    x = np.ascontiguousarray(values, np.float32).view(np.uint32)
    sign = (x >> 31).astype(np.uint32)
    mantissa = x & np.uint32((1 << 23) - 1)
    exponent = x & np.uint32(0xFF << 23)
    big = exponent >= np.uint32(0x47800000)
    nan = big & (mantissa != 0) & (exponent == np.uint32(0xFF << 23))
    inf_bits = (sign << 15) | np.uint32(0x1F << 10) | np.where(nan, np.uint32((1 << 23) - 1) >> 13, 0)
    with np.errstate(over="ignore"):
        normal = (sign << 15) | ((exponent - np.uint32(0x38000000)) >> 13) | (mantissa >> 13)
    tiny = exponent <= np.uint32(0x38000000)  # "denormals do not work for 3D, convert to zero"
    return np.where(big, inf_bits, np.where(tiny, np.uint32(0), normal)).astype(np.uint16)


def instance_custom(color) -> np.ndarray:
    """A MultiMesh instance's custom data as the Compatibility renderer's vertex shader reads it:
    the Color's float32 channels, each through make_half_float, unpacked to float32."""
    return make_half_float(np.asarray(color, np.float32)).view(np.float16).astype(np.float32)


def shader_clip_time(time: float, play) -> float:
    """The template's clip time in float32 on INSTANCE_CUSTOM as delivered (:func:`instance_custom`
    of the profile's packing): ((TIME − coarse) − remainder) · speed, each step rounded as the GPU
    rounds it."""
    f = np.float32
    return float(f(f(f(time) - f(play[1])) - f(play[2])) * f(play[3]))


def former_clip_time(time: float, start: float, speed: float) -> float:
    """The clip time the former layout (clip, start, speed, loop), start in one channel, gave on the
    same half floats: (TIME − half(start)) · half(speed)."""
    f = np.float32
    h = instance_custom([0.0, start, speed, 1.0])
    return float(f(f(time) - h[1]) * h[2])


def load_exr(texture: np.ndarray) -> np.ndarray:
    """The bone texture as Godot's tinyexr loader leaves it (RGBAH or RGBAF)."""
    if texture.dtype != np.float16:
        return texture.astype(np.float32)
    return make_half_float(texture.astype(np.float32)).view(np.float16)


# --- octahedral normals and tangents ----------------------------------------------------------


def octahedron_encode(v: np.ndarray) -> np.ndarray:
    """``Vector3::octahedron_encode`` in float32: (N, 3) → (N, 2) in [0, 1]."""
    v = np.asarray(v, F)
    n = v / (np.abs(v[:, 0]) + np.abs(v[:, 1]) + np.abs(v[:, 2]))[:, None]
    sx = np.where(n[:, 0] >= 0, F(1), F(-1))
    sy = np.where(n[:, 1] >= 0, F(1), F(-1))
    upper = n[:, 2] >= 0
    ox = np.where(upper, n[:, 0], (F(1) - np.abs(n[:, 1])) * sx)
    oy = np.where(upper, n[:, 1], (F(1) - np.abs(n[:, 0])) * sy)
    return np.stack([ox * F(0.5) + F(0.5), oy * F(0.5) + F(0.5)], axis=1).astype(F)


def octahedron_tangent_encode(t: np.ndarray, sign: np.ndarray) -> np.ndarray:
    """``Vector3::octahedron_tangent_encode``: the binormal sign folded into y."""
    res = octahedron_encode(t)
    y = np.maximum(res[:, 1], F(1.0) / F(32767.0)) * F(0.5) + F(0.5)
    res[:, 1] = np.where(np.asarray(sign) >= 0, y, F(1) - y)
    return res


def unorm16(v: np.ndarray) -> np.ndarray:
    """(uint16_t)CLAMP(v · 65535, 0, 65535): truncation, as _surface_set_data stores it."""
    return np.clip(np.asarray(v, F) * F(65535), 0, 65535).astype(np.uint16)


def oct_to_vec3(e: np.ndarray) -> np.ndarray:
    """The scene shader's ``oct_to_vec3`` (e in [-1, 1]²), float32."""
    e = np.asarray(e, F)
    v = np.stack([e[:, 0], e[:, 1], F(1) - np.abs(e[:, 0]) - np.abs(e[:, 1])], axis=1)
    t = np.maximum(-v[:, 2], F(0))
    v[:, :2] += t[:, None] * -np.sign(v[:, :2])
    return (v / np.linalg.norm(v, axis=1, keepdims=True).astype(F)).astype(F)


def stored_normals(n: np.ndarray) -> np.ndarray:
    """Normals as the vertex shader reads them from an uncompressed surface."""
    e = unorm16(octahedron_encode(n)).astype(F) / F(65535)
    return oct_to_vec3(e * F(2) - F(1))


def stored_tangents(t: np.ndarray) -> np.ndarray:
    """(V, 4) tangents (xyz, binormal sign) as the vertex shader reads them, uncompressed."""
    q = unorm16(octahedron_tangent_encode(t[:, :3], t[:, 3]))
    q[:, 0] = np.where((q[:, 0] == 0) & (q[:, 1] == 65535), 65535, q[:, 0])  # _surface_set_data's fix-up
    s = q.astype(F) / F(65535) * F(2) - F(1)
    xyz = oct_to_vec3(np.stack([s[:, 0], np.abs(s[:, 1]) * F(2) - F(1)], axis=1))
    return np.concatenate([xyz, np.sign(s[:, 1:2])], axis=1).astype(F)


def arbitrary_tangents(n: np.ndarray) -> np.ndarray:
    """_surface_set_data's tangent for a surface that has none: (n.z, −n.x, n.y) × n̂, w = 1. (The
    glTF importer generates MikkTSpace tangents where TEXCOORD_0 exists; a normal's storage error
    below holds for any tangent perpendicular to it, so this one stands in.)"""
    n = np.asarray(n, F)
    t = np.cross(np.stack([n[:, 2], -n[:, 0], n[:, 1]], axis=1), n / np.linalg.norm(n, axis=1, keepdims=True))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return np.hstack([t, np.ones((len(n), 1))]).astype(F)


def _rodrigues(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(V, 3, 3) rows of the rotation by ``angle`` about ``axis``: the scene shader's
    ``axis_angle_to_tbn`` (rows tangent, binormal, normal)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    omc = (1 - c) * axis
    sa = s * axis
    t = omc[:, 0:1] * axis + np.hstack([c, -sa[:, 2:3], sa[:, 1:2]])
    b = omc[:, 1:2] * axis + np.hstack([sa[:, 2:3], c, -sa[:, 0:1]])
    n = omc[:, 2:3] * axis + np.hstack([-sa[:, 1:2], sa[:, 0:1], c])
    return np.stack([t, b, n], axis=1).astype(F)


def stored_frames_compressed(n: np.ndarray, t4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals (V, 3) and tangents (V, 4) as the vertex shader reads them from a compressed
    surface: ``_get_axis_angle`` turns the frame (rows tangent, normal × tangent, normal) into an
    axis, stored 16-bit octahedral in the normal's slot, and an angle folded with the binormal sign
    into position.w, 16 bits (CLAMP'd to [0.500008, 1] or [0, 0.49999]); the shader rebuilds the
    frame with ``axis_angle_to_tbn``. The axis-angle is computed in float64 (scipy), Godot's
    ``Basis::get_axis_angle`` in float32: a difference near 1e-7, far under the 16-bit steps."""
    from scipy.spatial.transform import Rotation

    n = np.asarray(n, np.float64)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    t = np.asarray(t4[:, :3], np.float64)
    t = t / np.linalg.norm(t, axis=1, keepdims=True)
    b = np.cross(n, t)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    rotvec = Rotation.from_matrix(np.stack([t, b, n], axis=1)).as_rotvec()
    angle = np.linalg.norm(rotvec, axis=1)
    axis = np.where(angle[:, None] > 0, rotvec / np.maximum(angle, 1e-300)[:, None], [0.0, 1.0, 0.0])
    r = np.where(
        np.asarray(t4[:, 3]) < 0,
        np.clip((1.0 - angle / np.pi) * 0.5, 0.0, 0.49999),
        np.clip(angle / np.pi * 0.5 + 0.5, 0.500008, 1.0),
    )
    a = oct_to_vec3(unorm16(octahedron_encode(axis)).astype(F) / F(65535) * F(2) - F(1))
    e = unorm16(r).astype(F) / F(65535)
    sign = np.where(e > 0.5, F(1), F(-1))
    frame = _rodrigues(a, np.abs(e * F(2) - F(1)) * F(np.pi))
    return frame[:, 2], np.hstack([frame[:, 0], sign[:, None]]).astype(F)


#: Largest distance between a unit normal and Godot's 16-bit octahedral copy of it. Each stored
#: coordinate is truncated by less than 1/65535, i.e. 2/65535 in oct_to_vec3's [-1, 1] space, so
#: the 2-vector moves by under 2·√2/65535; on each face v = (e, 1 − |e.x| − |e.y|) has Jacobian
#: norm √3 and |v| ≥ 1/√3, so normalize(v) has Lipschitz constant ≤ √3 · √3 = 3.
OCTAHEDRAL_BOUND = 3.0 * 2.0 * np.sqrt(2.0) / 65535.0
#: The same for a compressed surface's axis-angle frame: the axis is an octahedral unit vector
#: (within OCTAHEDRAL_BOUND), and a rotated vector moves by at most twice the axis' error (at an
#: angle of π); the angle's 16 bits span 2π, truncated by under one step (the clamps near 0 move it
#: less, 5e-5 rad), which moves the normal by as much.
COMPRESSED_NORMAL_BOUND = 2.0 * OCTAHEDRAL_BOUND + 2.0 * np.pi / 65535.0


# --- UVs and positions under compression ------------------------------------------------------


def uv_scale(uv: np.ndarray, uv2: np.ndarray) -> np.ndarray:
    """_surface_set_data's uv_scale (4,) of one surface: zero when every UV and UV2 lies in [0, 1],
    else 2·max|v| per axis of each set (both sets scaled, whichever left the range)."""
    lo = np.minimum(np.minimum(uv.min(0), 0), np.minimum(uv2.min(0), 0))
    hi = np.maximum(np.maximum(uv.max(0), 0), np.maximum(uv2.max(0), 0))
    if lo.min() >= 0.0 and hi.max() <= 1.0:
        return np.zeros(4, F)
    m1 = np.maximum(np.abs(np.maximum(uv.max(0), 0)), np.abs(np.minimum(uv.min(0), 0)))
    m2 = np.maximum(np.abs(np.maximum(uv2.max(0), 0)), np.abs(np.minimum(uv2.min(0), 0)))
    return (np.concatenate([m1, m2]) * 2.0).astype(F)


def _quantize_uv(v: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """One UV set through the 16-bit packing and the shader's decode (float32)."""
    v = np.asarray(v, F)
    if not scale.any():
        return (unorm16(v).astype(F) / F(65535)).astype(F)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.nan_to_num(v / scale + F(0.5), nan=0.0, posinf=1.0, neginf=0.0)
    return ((unorm16(e).astype(F) / F(65535) - F(0.5)) * scale).astype(F)


def _quantize_positions(p: np.ndarray) -> np.ndarray:
    """One surface's positions as 16-bit fractions of its AABB and the shader's decode."""
    p = np.asarray(p, F)
    lo = p.min(0)
    size = np.maximum(p.max(0) - lo, F(1e-5))  # r_aabb.size.max(SMALL_VEC3)
    return (unorm16((p - lo) / size).astype(F) / F(65535) * size + lo).astype(F)


# --- the scene import -------------------------------------------------------------------------


@dataclass
class Surface:
    """One Godot surface: its slice of the imported vertex arrays, whether it is compressed and
    why not, its uv_scale, and its triangles (Godot vertex indices)."""

    start: int
    count: int
    compressed: bool
    why_uncompressed: str
    uv_scale: np.ndarray
    triangles: np.ndarray


@dataclass
class GodotImported(Imported):
    #: (G,) the bake's vertex (meshes and primitives in bake order) each Godot vertex holds
    source: np.ndarray = None
    #: (V,) the Godot vertex each of the bake's vertices became
    godot_of: np.ndarray = None
    surfaces: list[Surface] = field(default_factory=list)
    #: (G, 2) UV (TEXCOORD_0) as the shader reads it
    uv0: np.ndarray = None
    #: the surface arrays as the importer holds them before _surface_set_data stores them (Godot
    #: order): what generate_lods compares; raw_uv0 likewise
    raw: Vertices = None
    raw_uv0: np.ndarray = None

    def playback(self, clip: int, start: float, speed: float, loop: bool) -> np.ndarray:
        """INSTANCE_CUSTOM as Godot delivers it: the profile's packing (the docs' GDScript
        ``bonevat_playback``), then each channel through the Compatibility renderer's half floats."""
        from bonevat.engines.godot import playback_color

        return instance_custom(playback_color(clip, start, speed, loop))

    def in_source_order(self) -> Vertices:
        """The imported vertices gathered back into the bake's order (through the correspondence)."""
        v = self.vertices
        return Vertices(**{k: a[self.godot_of] for k, a in v.__dict__.items()})


def _texcoord0(files) -> list[np.ndarray]:
    """Every primitive's TEXCOORD_0 from the bake's GLB (bonevat always writes one)."""
    import pygltflib

    from bonevat.io.gltf_accessors import read_accessor

    g = pygltflib.GLTF2().load(str(files.folder / f"{files.meta['name']}.glb"))
    blob = g.binary_blob()

    def view(i):
        bv = g.bufferViews[i]
        start = bv.byteOffset or 0
        return blob[start : start + bv.byteLength], bv.byteStride

    return [
        read_accessor(g, p.attributes.TEXCOORD_0, view).astype(F)
        for node in g.nodes
        if node.mesh is not None
        for p in g.meshes[node.mesh].primitives
    ]


def _first_use_order(triangles: np.ndarray) -> np.ndarray:
    """Vertices in the order the index list first names them (SurfaceTool::index,
    meshopt_optimizeVertexFetchRemap)."""
    flat = triangles.reshape(-1)
    _, first = np.unique(flat, return_index=True)
    return flat[np.sort(first)]


def import_bake(
    files,
    compression: bool = False,
    hdr_as_srgb: bool = False,
    reorder: bool = True,
    seed: int = 0,
) -> GodotImported:
    """The bake as Godot holds it after import (see the module docstring). compression: the default
    mesh compression (Force Disable Compression off); reorder: the scene importer's vertex
    reordering (always done by Godot 4.4+; off only to look at one step alone)."""
    tex = load_exr(texture_as_stored(files))
    steps = ["EXR: tinyexr loader, half channels through make_half_float (subnormals → 0)"]
    if hdr_as_srgb:
        rgb = srgb_to_linear(np.clip(tex[..., :3].astype(np.float64), 0.0, None))
        tex = np.concatenate([rgb.astype(tex.dtype), tex[..., 3:]], axis=-1)
        steps.append("HDR as sRGB: Color::to_linear on every texel")
    rng = np.random.default_rng(seed)
    uv0s = _texcoord0(files)
    cols = {k: [] for k in ("position", "normal", "tangent", "color", "uv1", "uv2", "uv0")}
    raw = {k: [] for k in cols}
    source, surfaces, first, start = [], [], 0, 0
    prims = [p for _, ps in files.meshes for p in ps]
    for p, uv0 in zip(prims, uv0s, strict=True):
        v = len(p.positions)
        tris = (np.arange(v) if p.indices is None else p.indices).reshape(-1, 3)[:, [0, 2, 1]]
        if reorder:
            tris = tris[rng.permutation(len(tris))]  # stands in for meshopt's vertex-cache order
        order = _first_use_order(tris)
        inverse = np.full(v, -1, np.int64)
        inverse[order] = np.arange(len(order))
        normals = p.normals if p.normals is not None else None
        tangents = p.tangents
        why = _why_uncompressed(p, compression)
        s = Surface(start, len(order), not why, why, np.zeros(4, F), inverse[tris])
        pos = p.positions[order].astype(F)
        uv1 = p.uv1[order].astype(F)
        uv2 = (p.uv2 if p.uv2 is not None else np.zeros((v, 2), F))[order].astype(F)
        u0 = uv0[order]
        # COLOR_0: b / 255.0 (double) → Color (float) → uint8 truncation → the GPU's b' / 255
        stored = np.floor(np.clip((p.color[order] / 255.0).astype(F) * 255.0, 0.0, 255.0))
        color = stored.astype(F) / F(255.0)
        nrm = normals[order].astype(F) if normals is not None else np.zeros((len(order), 3), F)
        tan = tangents[order].astype(F) if tangents is not None else np.zeros((len(order), 4), F)
        for k, a in zip(raw, (pos, nrm, tan, color, uv1, uv2, u0), strict=True):
            raw[k].append(a)
        if s.compressed:
            s.uv_scale = uv_scale(u0, uv1)
            u0, uv1 = _quantize_uv(u0, s.uv_scale[:2]), _quantize_uv(uv1, s.uv_scale[2:])
            pos = _quantize_positions(pos)
            nrm, tan = stored_frames_compressed(nrm, tan if tangents is not None else arbitrary_tangents(nrm))
        else:
            nrm = stored_normals(nrm) if normals is not None else nrm
            tan = stored_tangents(tan) if tangents is not None else tan
        for k, a in zip(cols, (pos, nrm, tan, color, uv1, uv2, u0), strict=True):
            cols[k].append(a)
        source.append(first + order)
        surfaces.append(s)
        first += v
        start += len(order)
    arrays = {k: np.concatenate(a).astype(F) for k, a in cols.items()}
    uv0 = arrays.pop("uv0")
    raw_arrays = {k: np.concatenate(a).astype(F) for k, a in raw.items()}
    raw_uv0 = raw_arrays.pop("uv0")
    src = np.concatenate(source)
    godot_of = np.full(first, -1, np.int64)
    godot_of[src] = np.arange(len(src))
    if compression:
        steps.append("mesh compression per surface: uv_scale from UV and UV2, positions 16-bit in each AABB")
    steps.append("normals and tangents 16-bit octahedral (uncompressed surfaces)")
    if reorder:
        steps.append("vertices in Godot's order (SurfaceTool::index, ImporterMesh::optimize_indices)")
    return GodotImported(
        tex,
        Vertices(**arrays),
        lambda q: np.asarray(q),
        steps,
        source=src,
        godot_of=godot_of,
        surfaces=surfaces,
        uv0=uv0,
        raw=Vertices(**raw_arrays),
        raw_uv0=raw_uv0,
    )


def _why_uncompressed(p, compression: bool) -> str:
    """'' when _parse_meshes keeps ARRAY_FLAG_COMPRESS_ATTRIBUTES for this primitive, else why not."""
    if not compression:
        return "meshes/force_disable_compression"
    if p.normals is None:
        return "no NORMAL"
    if np.all(np.abs(p.positions[:, 2]) < CMP_EPSILON):
        return "flat in z (is_mesh_2d)"
    if p.tangents is not None:
        dot = np.abs(np.einsum("ij,ij->i", p.tangents[:, :3].astype(F), p.normals.astype(F)))
        if np.any(dot > 1e-4):
            return "a tangent not perpendicular to its normal (|t·n| > 1e-4)"
    return ""


def lod_merge(imported: GodotImported, colors_compared: bool = True, angle: float = NORMAL_MERGE_ANGLE):
    """(G,) for every Godot vertex the vertex a generated LOD's indices use instead of it:
    ``ImporterMesh::generate_lods``' merge (exact position, UV and UV2 within CMP_EPSILON2, normals
    within ``angle``, the same tangent sign, colours equal within CMP_EPSILON in current master;
    CUSTOM0 never), each merged set represented by its first vertex. Compares the arrays as the
    importer holds them (:attr:`GodotImported.raw`)."""
    r = imported.raw
    rep = np.arange(len(r.position))
    threshold = np.cos(np.deg2rad(angle))
    for s in imported.surfaces:
        groups: dict[bytes, list[int]] = {}
        for g in range(s.start, s.start + s.count):
            key = r.position[g].tobytes()
            for k in groups.get(key, []):
                same = (
                    np.sum((imported.raw_uv0[g] - imported.raw_uv0[k]) ** 2) < CMP_EPSILON2
                    and np.sum((r.uv1[g] - r.uv1[k]) ** 2) < CMP_EPSILON2
                    and float(r.normal[k] @ r.normal[g]) > threshold
                    and (r.tangent[g, 3] < 0) == (r.tangent[k, 3] < 0)
                    and (not colors_compared or bool(np.all(np.abs(r.color[g] - r.color[k]) < CMP_EPSILON)))
                )
                if same:
                    rep[g] = k
                    break
            else:
                groups.setdefault(key, []).append(g)
    return rep


#: .gdshader → GLSL 4.50 compute source: (pattern, replacement, why). Every rule must match the
#: emitted shader (tests/test_engines_godot.py checks), so a change to the shader that outdates a
#: rule fails.
RULES = (
    (r"^shader_type spatial;\n", "", "GLSL has no shader type declaration"),
    (
        r"^uniform sampler2D bv_bones\s*:[^;]*;",
        "layout(set = 0, binding = 1) uniform texture2D bv_bones;",
        "the sampler uniform with Godot's hints → the harness's texture (texelFetch needs no sampler)",
    ),
    (r"^uniform (\w+) (\w+) = ([^;]*);", r"\1 \2 = \3;", "other uniforms: globals holding their defaults"),
    (r"\bvoid vertex\(\)", "void godot_vertex()", "Godot's vertex stage → a function the entry calls"),
)
#: Godot's vertex-stage built-ins the shader reads or writes, as GLSL globals (private per invocation).
BUILTINS = (
    "vec3 VERTEX; vec3 NORMAL; vec3 TANGENT; vec4 COLOR; vec2 UV2; vec4 CUSTOM0; vec4 INSTANCE_CUSTOM; "
    "float TIME;"
)
GODOT_ONLY = ("shader_type", "render_mode", "hint_", "filter_nearest", "repeat_disable", "void vertex()")


def to_glsl(gdshader: str) -> tuple[str, list[int]]:
    """The shader's declarations and functions as GLSL, and how often each rule of RULES matched."""
    text, hits = gdshader, []
    for pattern, replacement, _ in RULES:
        text, n = re.subn(pattern, replacement, text, flags=re.M)
        hits.append(n)
    return text, hits


def kernel(gdshader: str) -> str:
    body, _ = to_glsl(gdshader)
    return f"""#version 450
#extension GL_EXT_samplerless_texture_functions : require
layout(local_size_x = 64) in;
// params: (time, count); playback: INSTANCE_CUSTOM as Godot delivers it (GodotImported.playback)
layout(set = 0, binding = 0) uniform Params {{ vec4 params; vec4 playback; }};
layout(set = 0, binding = 2, std430) readonly buffer B0 {{ vec4 in_pos[]; }};
layout(set = 0, binding = 3, std430) readonly buffer B1 {{ vec4 in_nrm[]; }};
layout(set = 0, binding = 4, std430) readonly buffer B2 {{ vec4 in_tan[]; }};
layout(set = 0, binding = 5, std430) readonly buffer B3 {{ vec4 in_col[]; }};
layout(set = 0, binding = 6, std430) readonly buffer B4 {{ vec4 in_uv[]; }};
layout(set = 0, binding = 7, std430) buffer O0 {{ vec4 out_pos[]; }};
layout(set = 0, binding = 8, std430) buffer O1 {{ vec4 out_nrm[]; }};
layout(set = 0, binding = 9, std430) buffer O2 {{ vec4 out_tan[]; }};
{BUILTINS}
{body}
void main() {{
    uint i = gl_GlobalInvocationID.x;
    if (i >= uint(params.y)) return;
    VERTEX = in_pos[i].xyz;
    NORMAL = in_nrm[i].xyz;
    TANGENT = in_tan[i].xyz;
    COLOR = in_col[i];
    UV2 = in_uv[i].xy;
    CUSTOM0 = vec4(in_uv[i].zw, 0.0, 0.0);
    INSTANCE_CUSTOM = playback;
    TIME = params.x;
    godot_vertex();
    out_pos[i] = vec4(VERTEX, 1.0);
    out_nrm[i] = vec4(NORMAL, 0.0);
    out_tan[i] = vec4(TANGENT, in_tan[i].w);
}}
"""
