"""The numpy decoder: the executable specification of what every shader computes.

It reads only what a bake wrote (texture texels, packed vertex attributes, metadata) and does the
shader's arithmetic in the dtype it is given: float32 inputs reproduce a GPU, float64 inputs
isolate the encoding from rounding. Written for clarity, not speed: the faster skinners of
:mod:`bonevat.decode.gathers`, :mod:`bonevat.decode.linear` and :mod:`bonevat.decode.compiled` are
tested against this module, and :func:`evaluate` takes the set of skinners to use as an argument.

Contents: the packed influences (:func:`unpack_influences`), frame addressing
(:func:`frame_position`, :class:`BoneTexture`), the skinners of every mode (:func:`skin_lbs`,
:func:`skin_matrix`, :func:`skin_dqs`, :func:`skin_vertex`) and the per-bone matrices lbs and matrix
are linear in, :func:`evaluate`, and the four features built on them: cross-fades
(:func:`evaluate_blend`), root motion (:func:`evaluate_root_motion`), influence LOD
(:func:`keep_influences`) and motion vectors (:func:`evaluate_motion`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from bonevat.encode.layout import PIVOT_ROW, TEXEL_LAYOUTS
from bonevat.encode.texture import TextureLayout


def unpack_influences(
    color: np.ndarray, uv1: np.ndarray, uv2: np.ndarray | None, layout: str
) -> tuple[np.ndarray, np.ndarray]:
    """Packed attributes → bones (V, 4) int64 and weights (V, 4) float32, as a shader decodes them.

    color : (V, 4) uint8 or uint16 COLOR_0 (the GPU reads value / 255 or / 65535);
    uv1, uv2 : (V, 2) float TEXCOORD_n.
    """
    c = color.astype(np.float32) / np.float32(np.iinfo(color.dtype).max)
    return influences_of(c, uv1, uv2, layout)


#: compact7's two low bits of w0 (bit 7 of the alpha byte, bit 10 of TEXCOORD_1.x) count steps of
#: 1/1020, a quarter of an 8-bit step, moved from w1 to w0.
W0_LOW_STEP = np.float32(1.0 / 1020.0)


def influences_of(
    c: np.ndarray, uv1: np.ndarray, uv2: np.ndarray | None, layout: str
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`unpack_influences` from COLOR_0 as the vertex shader reads it, (V, 4) float in 0..1.

    compact7 (``INFLUENCE_LAYOUTS``): the alpha byte a = i0 + 128·b and TEXCOORD_1.x =
    i1 + 128·(i3 >> 4) + 1024·c carry w0's low bits e = b + 2c, which move e / 1020 from w1 to w0:
    w0 = r + e / 1020, w1 = g − e / 1020, w2 = b, w3 = 1 − (r + g + b) as before. A bake that leaves
    them zero (16-bit weights, bakes before them) decodes exactly as without them.
    """
    c = np.asarray(c, np.float32)
    w = np.empty((len(c), 4), dtype=np.float32)
    w[:, :3] = c[:, :3]
    w[:, 3] = np.float32(1.0) - (c[:, 0] + c[:, 1] + c[:, 2])
    uv1 = np.asarray(uv1, np.float32)
    if layout == "compact7":
        a = np.floor(c[:, 3] * np.float32(255.0) + np.float32(0.5)).astype(np.int64)
        x, y = np.floor(uv1 + np.float32(0.5)).astype(np.int64).T  # integers an import kept within 0.5
        bones = np.stack([a & 127, x & 127, y & 127, ((x >> 3) & 0x70) | (y >> 7)], axis=1)
        moved = ((a >> 7) + 2 * (x >> 10)).astype(np.float32) * W0_LOW_STEP
        w[:, 0] += moved
        w[:, 1] -= moved
    elif layout == "wide11":
        bones = np.floor(np.concatenate([uv1, np.asarray(uv2, np.float32)], axis=1) + np.float32(0.5))
    else:
        raise ValueError(f"unknown influence layout {layout}")
    return bones.astype(np.int64), w


def _unit(v: np.ndarray) -> np.ndarray:
    """Vectors over the last axis scaled to unit length (zero vectors stay zero)."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), v.dtype.type(1e-30))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross is slow on small trailing axes)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate v : (..., 3) by unit quaternions q : (..., 4): v + 2w(q×v) + 2q×(q×v)."""
    qv = q[..., :3]
    t = 2.0 * _cross(qv, v)
    return v + q[..., 3:4] * t + _cross(qv, t)


@dataclass(frozen=True)
class ClipRows:
    """Where a clip's frames sit and how it plays.

    first_row : texture row of frame 0; frames : count; rate : frames per second (of the last
        section where the clip has sections)
    duration : seconds from the first frame to the last
    period : seconds of one loop: the duration when the last pose repeats the first (a closed
        clip), else one frame longer, the extra interval blending the last frame into the first
    sections : None for evenly spaced frames, else ((K, F, m), ...): from key interval K on (key
        intervals of 1 / key_rate seconds from the clip's start) frame F is on key K and each key
        interval holds m frame intervals; K and F increase from (0, 0)
    key_rate : keys per second of the sections' key intervals (0 without sections)
    """

    first_row: int
    frames: int
    rate: float
    duration: float
    period: float
    sections: tuple | None = None
    key_rate: float = 0.0


def _section_frame(clip: ClipRows, local):
    """Clip-local seconds (within one period) → frame number, through the clip's sections."""
    x = local * clip.key_rate
    f = np.zeros(np.shape(x))
    for k, first, m in clip.sections:  # the last section starting at or before x wins
        f = np.where(x >= k, first + (x - k) * m, f)
    return f


def frame_position(clip: ClipRows, t, loop: bool):
    """Time t (seconds from the clip's start) → (frame a, frame b, fraction u) as a shader does.

    loop: t wraps modulo the period and the last frame blends into the first; otherwise t clamps
    to [0, duration].
    """
    t = np.asarray(t, dtype=np.float64)
    if clip.frames < 2 or clip.period <= 0.0:
        zero = np.zeros(t.shape, dtype=np.int64)
        return zero, zero, np.zeros(t.shape)
    last = clip.frames - 1
    local = np.mod(t, clip.period) if loop else np.clip(t, 0.0, clip.duration)
    f = local * clip.rate if clip.sections is None else _section_frame(clip, local)
    if not loop:  # held at the end: the last frame itself, not duration × rate rounded below it
        f = np.where(t < clip.duration, f, float(last))
    a = np.minimum(np.floor(f), last).astype(np.int64)
    u = np.minimum(f - a, 1.0)
    b = np.where(a < last, a + 1, 0 if loop else last)
    return a, b, u


def frame_times(clip: ClipRows) -> np.ndarray:
    """(frames,) seconds from the clip's start of each stored frame."""
    if clip.frames < 2 or clip.rate <= 0.0:
        return np.zeros(1)
    if clip.sections is None:
        return np.arange(clip.frames) / clip.rate
    f = np.arange(clip.frames, dtype=np.float64)
    x = np.zeros(clip.frames)
    for k, first, m in clip.sections:
        x = np.where(f >= first, k + (f - first) / m, x)
    return x / clip.key_rate


class BoneTexture:
    """A bone texture with its layout, decoded on the CPU exactly as a shader would."""

    def __init__(self, image: np.ndarray, layout: TextureLayout, clips: list[ClipRows]):
        self.image = image
        self.layout = layout
        self.clips = clips
        self.spec = TEXEL_LAYOUTS[layout.mode]
        bones = np.arange(layout.bones)
        if self.spec.pivot:
            x, y = layout.address(PIVOT_ROW, bones)
            self.pivots = image[y, x, :3]
        else:
            self.pivots = np.zeros((layout.bones, 3), dtype=image.dtype)

    def row_texels(self, row: int) -> np.ndarray:
        """(B, T, 4) texels of every bone in texture row ``row``."""
        bones = np.arange(self.layout.bones)
        ks = np.arange(self.layout.texels_per_bone)
        x, y = self.layout.address(row, bones[:, None], ks[None, :])
        return self.image[y, x]

    def frame_texels(self, clip: int, frame: int) -> np.ndarray:
        return self.row_texels(self.clips[clip].first_row + frame)

    def frames_texels(self, clip: int, frames) -> np.ndarray:
        """(N, B, T, 4) texels of every bone in each of the clip's frames ``frames`` (N,): one
        :meth:`frame_texels` per frame, addressed at once."""
        rows = self.clips[clip].first_row + np.asarray(frames, dtype=np.int64)
        bones = np.arange(self.layout.bones)
        ks = np.arange(self.layout.texels_per_bone)
        x, y = self.layout.address(rows[:, None, None], bones[None, :, None], ks[None, None, :])
        return self.image[y, x]

    def pose(self, clip: int, t: float, loop: bool = True, interpolate: bool = True) -> np.ndarray:
        """(B, T, 4) texels of every bone at time t, blended between frames like the shader."""
        a, b, u = frame_position(self.clips[clip], t, loop)
        ta = self.frame_texels(clip, int(a))
        if not interpolate:
            return ta
        tb = self.frame_texels(clip, int(b))
        return blend(self.layout.mode, ta, tb, ta.dtype.type(u))


def blend(mode: str, a: np.ndarray, b: np.ndarray, u) -> np.ndarray:
    """Blend two frames' texels (..., B, T, 4) at fraction u per the mode's interpolation rule.

    Every mode lerps its texels: lbs renormalises the quaternion afterwards (nlerp), dqs the dual
    quaternion after blending influences, matrix needs nothing more. Signs are continuous along
    frames, so the lerp takes the short arc.
    """
    return a + (b - a) * u


def skin_lbs(
    positions: np.ndarray,
    normals: np.ndarray | None,
    bones: np.ndarray,
    weights: np.ndarray,
    texels: np.ndarray,
    pivots: np.ndarray,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Skin with translation+quaternion texels: v' = Σ w · (s · rotate(q, v − p) + p + (D(p) − p)).

    positions : (V, 3); normals : (V, 3) or None; bones : (V, 4) int; weights : (V, 4)
    texels : (..., B, 2, 4) (D(p) − p, s), (q.xyzw) per bone, optionally for several frames
    pivots : (B, 3) → positions (..., V, 3) and normals (..., V, 3), the latter rotated by the
    influences' rotations, blended and normalised. Quaternions are normalised first: the nlerp of
    interpolation and the rounding of storage both leave them slightly off unit length.
    """
    dt = texels.dtype
    q = texels[..., 1, :]
    q = q / np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    qi = q[..., bones, :]  # (..., V, 4, 4)
    t0 = texels[..., 0, :][..., bones, :]  # (..., V, 4, 4): D(p) − p, s
    piv = pivots.astype(dt)[bones]
    local = positions.astype(dt)[:, None, :] - piv
    w = weights.astype(dt)[..., None]
    moved = t0[..., 3:4] * quat_rotate(qi, local) + (piv + t0[..., :3])
    pos = np.sum(w * moved, axis=-2)
    nrm = None
    if normals is not None:
        n = np.sum(w * quat_rotate(qi, normals.astype(dt)[:, None, :]), axis=-2)
        nrm = _unit(n)
    return pos, nrm


def skin_matrix(
    positions: np.ndarray,
    normals: np.ndarray | None,
    bones: np.ndarray,
    weights: np.ndarray,
    texels: np.ndarray,
    pivots: np.ndarray,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Skin with pre-baked 3×4 rows [A | D(p) − p]: v' = Σ w · (A (v − p) + p + (D(p) − p)).

    texels : (..., B, 3, 4). Normals are A n blended and normalised (exact for rotation and
    uniform scale, the mode's common case).
    """
    dt = texels.dtype
    m = texels[..., bones, :, :]  # (..., V, 4, 3, 4)
    piv = pivots.astype(dt)[bones]
    local = positions.astype(dt)[:, None, :] - piv
    w = weights.astype(dt)[..., None]
    moved = np.einsum("...kij,...kj->...ki", m[..., :3], local) + piv + m[..., 3]
    pos = np.sum(w * moved, axis=-2)
    nrm = None
    if normals is not None:
        n = np.sum(w * np.einsum("...kij,...j->...ki", m[..., :3], normals.astype(dt)), axis=-2)
        nrm = _unit(n)
    return pos, nrm


def skin_dqs(
    positions: np.ndarray,
    normals: np.ndarray | None,
    bones: np.ndarray,
    weights: np.ndarray,
    texels: np.ndarray,
    pivots: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Dual quaternion skinning. texels : (..., B, 2, 4) real, dual (about the origin).

    Influences blend with the antipodality fix against the first influence, the blend is divided
    by the norm of its real part, the position is moved by the resulting rigid transform and the
    normal rotated by its real part.
    """
    dt = texels.dtype
    real = texels[..., 0, :][..., bones, :]  # (..., V, 4, 4)
    dual = texels[..., 1, :][..., bones, :]
    sign = np.where(np.sum(real * real[..., :1, :], axis=-1, keepdims=True) < 0, -1.0, 1.0).astype(dt)
    w = weights.astype(dt)[..., None] * sign
    br = np.sum(w * real, axis=-2)
    bd = np.sum(w * dual, axis=-2)
    inv = 1.0 / np.sqrt(np.sum(br * br, axis=-1, keepdims=True))
    br, bd = br * inv, bd * inv
    rv, rw, dv, dw = br[..., :3], br[..., 3:4], bd[..., :3], bd[..., 3:4]
    trans = 2.0 * (rw * dv - dw * rv + _cross(rv, dv))
    pos = quat_rotate(br, positions.astype(dt)) + trans
    nrm = None
    if normals is not None:
        nrm = quat_rotate(br, normals.astype(dt))
    return pos, nrm


def skin_vertex(
    positions: np.ndarray,
    normals: np.ndarray | None,
    bones: np.ndarray,
    weights: np.ndarray,
    texels: np.ndarray,
    pivots: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Classic vertex VAT: the texels are the vertices. texels : (..., V, 2, 4) for exactly the V
    vertices given, in order; positions, bones and weights only set V."""
    pos = texels[..., : len(positions), 0, :3]
    nrm = None
    if normals is not None:
        n = texels[..., : len(positions), 1, :3]
        nrm = _unit(n)
    return pos, nrm


#: The specification's skinning function of each mode, all with the signature of :func:`skin_lbs`.
#: Every other implementation is a mapping of the same keys to functions of the same signature.
SPEC_SKINNERS = MappingProxyType(
    {"lbs": skin_lbs, "matrix": skin_matrix, "dqs": skin_dqs, "vertex": skin_vertex}
)


def bone_affines(mode: str, texels: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """The 3×4 matrix [A | c] per bone and frame that the mode's skinner applies to a vertex, in
    float64: v' = Σ w · (A v + c) for lbs and matrix, whose skin is linear in these (dqs normalises
    each vertex's blend, so it has none). texels : (..., B, T, 4) of any float dtype, decoded as
    the skinners read them (the lbs quaternion normalised first); pivots : (B, 3) → (..., B, 3, 4).

    lbs: A = s R(q / |q|), c = p + (D(p) − p) − A p; matrix: A the stored rows, c = p + (D(p) − p)
    − A p. Texture slots past the pivots (root motion) are dropped: skinning never reads them.
    """
    return np.moveaxis(affine_components(mode, texels, pivots), (0, 1), (-2, -1))


def affine_components(mode: str, texels: np.ndarray, pivots: np.ndarray, dtype=np.float64) -> np.ndarray:
    """:func:`bone_affines` component-major: (3, 4, ..., B) in ``dtype`` (and computed in it), [i, j]
    the entry of row i, column j (column 3 the translation c) of every bone and frame."""
    if mode not in ("lbs", "matrix"):
        raise ValueError(f"the {mode} mode's skin is not linear in per-bone matrices")
    p = np.asarray(pivots, dtype=dtype)
    t = np.moveaxis(np.asarray(texels[..., : len(p), :, :], dtype=dtype), (-2, -1), (0, 1))
    out = np.empty((3, 4, *t.shape[2:]), dtype)
    if mode == "lbs":
        out[:, :3] = rotation_components(t[1])
        out[:, :3] *= t[0, 3]
        moved = t[0, :3]
    else:
        out[:, :3] = t[:3, :3]
        moved = t[:3, 3]
    px, py, pz = p[:, 0], p[:, 1], p[:, 2]
    for i in range(3):
        out[i, 3] = p[:, i] + moved[i] - (out[i, 0] * px + out[i, 1] * py + out[i, 2] * pz)
    return out


def rotation_components(q: np.ndarray) -> np.ndarray:
    """q : (4, ...) quaternion components xyzw, any length → (3, 3, ...) R(q / |q|) in q's dtype."""
    x, y, z, w = q
    r = 2.0 / (x * x + y * y + z * z + w * w)
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
    out = np.empty((3, 3, *x.shape), q.dtype)
    out[0, 0] = 1.0 - r * (yy + zz)
    out[0, 1] = r * (xy - wz)
    out[0, 2] = r * (xz + wy)
    out[1, 0] = r * (xy + wz)
    out[1, 1] = 1.0 - r * (xx + zz)
    out[1, 2] = r * (yz - wx)
    out[2, 0] = r * (xz - wy)
    out[2, 1] = r * (yz + wx)
    out[2, 2] = 1.0 - r * (xx + yy)
    return out


def skin_matrices(
    positions: np.ndarray, bones: np.ndarray, weights: np.ndarray, mats: np.ndarray
) -> np.ndarray:
    """Reference linear blend skinning. mats : (..., B, 4, 4) → positions (..., V, 3).

    The influences' matrices are blended first, then applied once.
    """
    m = np.sum(weights[:, :, None, None] * mats[..., bones, :3, :], axis=-3)  # (..., V, 3, 4)
    return np.einsum("...ij,...j->...i", m[..., :3], positions) + m[..., 3]


def evaluate(
    files,
    clip: int,
    t: float,
    loop: bool = True,
    interpolate: bool = True,
    normals: bool = False,
    texels: np.ndarray | None = None,
    influences: int = 4,
    skinners: Mapping = SPEC_SKINNERS,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Skinned positions (V, 3) float32 of every encoded vertex, meshes in metadata order, at
    time t (seconds from the clip's start), and the normals (V, 3) when asked.

    influences : 4, 2 or 1, the shaders' ``BV_INFLUENCES`` (see :func:`keep_influences`).
    skinners : the skinner of each mode (:data:`SPEC_SKINNERS`, or an implementation tested
    against it, e.g. :data:`bonevat.decode.SKINNERS`).

    ``files`` is a :class:`bonevat.io.bake_reader.BakeFiles`: the decoder reads only the bake.
    ``texels`` : the pose to skin with instead of the clip's at t (see :func:`evaluate_blend`).
    """
    tex = files.texture
    layout = files.meta["meshes"]["influences"]["layout"]
    if texels is None:
        texels = tex.pose(clip, t, loop=loop, interpolate=interpolate)
    pos_out, nrm_out = [], []
    first = 0
    for _, prims in files.meshes:
        for p in prims:
            if tex.layout.mode == "vertex":  # this primitive's slots of the per-vertex texture
                count = len(p.positions)
                pos, nrm = skin_vertex(p.positions, p.normals, None, None, texels[first : first + count])
                first += count
                pos_out.append(pos)
                if normals:
                    nrm_out.append(nrm if nrm is not None else np.zeros_like(pos))
                continue
            bones, w = keep_influences(*unpack_influences(p.color, p.uv1, p.uv2, layout), influences)
            nrm_in = p.normals if normals else None
            if normals and nrm_in is None:
                nrm_in = np.zeros_like(p.positions)
            pos, nrm = skinners[tex.layout.mode](p.positions, nrm_in, bones, w, texels, tex.pivots)
            pos_out.append(pos)
            if normals:
                nrm_out.append(nrm)
    pos = np.concatenate(pos_out).astype(np.float32)
    return pos, (np.concatenate(nrm_out).astype(np.float32) if normals else None)


# --- crossfade ---


def blend_poses(mode: str, a: np.ndarray, b: np.ndarray, w) -> np.ndarray:
    """Cross-fade two poses' texels (..., B, T, 4): A at w = 0, B at w = 1, per bone.

    lbs: the quaternion of B is sign-aligned to A's (q and −q are one rotation), then both texels
    lerp: the rotation is the nlerp along the short arc (normalised where it is skinned), the pivot
    motion and the uniform scale lerp. dqs: the dual quaternion of B (real and dual part) is
    sign-aligned by its real part, then both lerp (dual quaternion linear blending of the two
    poses). matrix: the 3×4 rows lerp; the blended linear part is not a rotation (it shrinks by
    cos(θ/2) at w = ½ between rotations θ apart), see docs/shaders.md, "Cross-fades".
    The poses are blended as stored (frame interpolation leaves them within 1 − cos(Δθ/2) of unit
    length for a frame step Δθ), so w = 0 gives A's texels exactly.
    """
    dt = a.dtype
    w = dt.type(w)
    if mode in ("lbs", "dqs"):
        k = 1 if mode == "lbs" else 0
        flip = np.sum(a[..., k, :] * b[..., k, :], axis=-1) < 0  # (..., B)
        b = b.copy()
        if mode == "lbs":
            b[..., 1, :] = np.where(flip[..., None], -b[..., 1, :], b[..., 1, :])
        else:
            b = np.where(flip[..., None, None], -b, b)
    return a + (b - a) * w


def pose_blend(
    texture: BoneTexture,
    clip_a: int,
    t_a: float,
    clip_b: int,
    t_b: float,
    w: float,
    loop: bool = True,
    interpolate: bool = True,
) -> np.ndarray:
    """(B, T, 4) texels of every bone cross-faded from clip_a at t_a (w = 0) to clip_b at t_b
    (w = 1), as ``bv_skin_blend`` computes them: each pose as :meth:`BoneTexture.pose`, then
    :func:`blend_poses`."""
    a = texture.pose(clip_a, t_a, loop=loop, interpolate=interpolate)
    b = texture.pose(clip_b, t_b, loop=loop, interpolate=interpolate)
    return blend_poses(texture.layout.mode, a, b, w)


def evaluate_blend(
    files,
    clip_a: int,
    t_a: float,
    clip_b: int,
    t_b: float,
    w: float,
    loop: bool = True,
    interpolate: bool = True,
    normals: bool = False,
    skinners: Mapping = SPEC_SKINNERS,
    space: str = "mesh",
) -> tuple[np.ndarray, np.ndarray | None]:
    """Skinned positions (and normals) of every encoded vertex cross-faded from clip_a at t_a to
    clip_b at t_b by w, as :func:`evaluate` (bone modes only: the vertex baseline has no bones).

    space : "mesh" blends each bone's mesh-space texels (:func:`pose_blend`, ``bv_skin_blend``);
    "joint" blends every joint's local transform and composes the hierarchy
    (:func:`joint_pose_blend`, ``bv_pose_pass`` then ``bv_skin_pose``)."""
    if files.texture.layout.mode not in ("lbs", "matrix", "dqs"):
        raise ValueError("cross-fades need a bone mode (lbs, matrix, dqs)")
    if not 0.0 <= float(w) <= 1.0:
        raise ValueError(f"a cross-fade's weight must lie in [0, 1], not {float(w):g}")
    if space == "joint":
        skeleton = joint_skeleton(files.meta)
        texels = joint_pose_blend(
            files.texture, skeleton, clip_a, t_a, clip_b, t_b, w, loop=loop, interpolate=interpolate
        )
    elif space == "mesh":
        texels = pose_blend(files.texture, clip_a, t_a, clip_b, t_b, w, loop=loop, interpolate=interpolate)
    else:
        raise ValueError(f"a cross-fade's space is 'mesh' or 'joint', not {space!r}")
    return evaluate(
        files,
        clip_a,
        t_a,
        loop=loop,
        interpolate=interpolate,
        normals=normals,
        texels=texels,
        skinners=skinners,
    )


# --- jointfade ---
# A cross-fade blended in joint space, as a rig's animation graph blends two states. The bake
# stores mesh-space deltas D only; each bone's world G = D · bind (bind = bones[].bind) determines
# its parent-relative transform L = G_parent⁻¹ · G (a root's L is its G), which is blended:
# rotation slerped on the short arc, the remaining stretch S (L's linear part = R(q) · S; a
# uniform scale for lbs and dqs) and the translation lerped. The blended locals compose down the
# hierarchy again, G = L_root · … · L_parent · L, and D = G · bind⁻¹ is written back in the bake's
# own encoding. No texels beyond today's: the skeleton (parents, bind, bind⁻¹) comes from
# bonevat.json. At w = 0 the locals compose back to A's worlds, so the pose is A's within float
# rounding (B's at w = 1).


class JointSkeleton(NamedTuple):
    """What a joint-space blend needs of a bake's skeleton (:func:`joint_skeleton`).

    parents (B,) int64, −1 for a root; depth (B,) int64, a root's 0; bind, inverse_bind
    (B, 4, 4) float64 (bone → mesh space at the bind pose, and its inverse); names (B,) str.
    """

    parents: np.ndarray
    bind: np.ndarray
    inverse_bind: np.ndarray
    depth: np.ndarray
    names: tuple


def joint_skeleton(meta: Mapping) -> JointSkeleton:
    """The skeleton of a bake (its bonevat.json, parsed) for :func:`joint_pose_blend`. Raises
    ValueError for a vertex-mode bake (no bones) and for a bake that stores no bind matrices or
    parents (bones[].bind, bones[].parent: made before bonevat stored them; bake it again)."""
    name = meta.get("name", "?")
    if meta.get("mode") == "vertex":
        raise ValueError(f"bake '{name}' is a vertex-VAT bake: it has no bones to cross-fade in joint space")
    bones = meta.get("bones") or []
    if not bones or not all("bind" in b and "parent" in b for b in bones):
        raise ValueError(
            f"bake '{name}' stores no bind matrices and parents (bones[].bind, bones[].parent), which a "
            "joint-space cross-fade needs: bake it again"
        )
    parents = np.array([int(b["parent"]) for b in bones], dtype=np.int64)
    count = len(parents)
    if parents.min() < -1 or parents.max() >= count:
        raise ValueError(f"bake '{name}': bones[].parent must lie in [-1, {count})")
    depth = np.full(count, -1, dtype=np.int64)
    for b in range(count):
        chain = [b]
        while depth[chain[-1]] < 0 and parents[chain[-1]] >= 0:
            chain.append(int(parents[chain[-1]]))
            if len(chain) > count:
                raise ValueError(f"bake '{name}': bones[].parent forms a cycle through '{bones[b]['name']}'")
        base = depth[chain[-1]] if depth[chain[-1]] >= 0 else 0
        for k, j in enumerate(reversed(chain)):
            if depth[j] < 0:
                depth[j] = base + k
    bind = np.array([b["bind"] for b in bones], dtype=np.float64)
    return JointSkeleton(parents, bind, np.linalg.inv(bind), depth, tuple(b["name"] for b in bones))


def skeleton_table(skeleton: JointSkeleton) -> np.ndarray:
    """(7, B, 4) float32 texels the pose pass reads (a texture of width B, or a buffer row after
    row): row 0 (parent index, depth, 0, 0), rows 1–3 bind's rows, rows 4–6 bind⁻¹'s rows."""
    count = len(skeleton.parents)
    out = np.zeros((7, count, 4), np.float32)
    out[0, :, 0] = skeleton.parents
    out[0, :, 1] = skeleton.depth
    out[1:4] = np.moveaxis(skeleton.bind[:, :3, :], 1, 0)
    out[4:7] = np.moveaxis(skeleton.inverse_bind[:, :3, :], 1, 0)
    return out


def require_same_skeleton(a: JointSkeleton, b: JointSkeleton, where: str = "") -> None:
    """Raise ValueError unless two skeletons name the same bones with the same parents: a joint-space
    fade composes one hierarchy, so both clips must pose it."""
    if a.names != b.names or not np.array_equal(a.parents, b.parents):
        differ = next((i for i, (na, nb) in enumerate(zip(a.names, b.names, strict=False)) if na != nb), None)
        if differ is None and len(a.names) == len(b.names):
            differ = int(np.flatnonzero(a.parents != b.parents)[0])
        detail = (
            f"bone {differ} is '{a.names[differ]}' (parent {a.parents[differ]}) and "
            f"'{b.names[differ]}' (parent {b.parents[differ]})"
            if differ is not None and differ < min(len(a.names), len(b.names))
            else f"{len(a.names)} and {len(b.names)} bones"
        )
        raise ValueError(f"{where}{': ' if where else ''}the two clips' skeletons differ ({detail})")


def pose_affines(mode: str, texels: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """(..., B, 3, 4) [A | c] of the texels (..., B, T, 4) as one influence of weight 1 reads them,
    in the texels' dtype: lbs s R(q / |q|) about the pivot, matrix the rows about the pivot, dqs the
    rigid motion of the dual quaternion divided by its real part's norm."""
    dt = texels.dtype
    p = np.asarray(pivots, dtype=dt)[: texels.shape[-3]]
    out = np.empty((*texels.shape[:-2], 3, 4), dt)
    if mode == "dqs":
        real, dual = texels[..., 0, :], texels[..., 1, :]
        inv = 1.0 / np.sqrt(np.sum(real * real, axis=-1, keepdims=True))
        real, dual = real * inv, dual * inv
        rv, rw, dv, dw = real[..., :3], real[..., 3:4], dual[..., :3], dual[..., 3:4]
        out[..., :3] = np.moveaxis(rotation_components(np.moveaxis(real, -1, 0)), (0, 1), (-2, -1))
        out[..., 3] = 2.0 * (rw * dv - dw * rv + _cross(rv, dv))
        return out
    if mode == "lbs":
        a = np.moveaxis(rotation_components(np.moveaxis(texels[..., 1, :], -1, 0)), (0, 1), (-2, -1))
        out[..., :3] = a * texels[..., 0, 3][..., None, None]
        moved = texels[..., 0, :3]
    elif mode == "matrix":
        out[..., :3] = texels[..., :3, :3]
        moved = texels[..., :3, 3]
    else:
        raise ValueError(f"the {mode} mode has no bones to cross-fade")
    out[..., 3] = p + moved - np.einsum("...ij,...j->...i", out[..., :3], p)
    return out


def affine_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The 3×4 affine a ∘ b of stacks (..., 3, 4): [A_a A_b | A_a c_b + c_a]."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), np.result_type(a, b))
    out[..., :3] = a[..., :3] @ b[..., :3]
    out[..., 3] = np.einsum("...ij,...j->...i", a[..., :3], b[..., 3]) + a[..., 3]
    return out


def affine_inverse(m: np.ndarray) -> np.ndarray:
    """The inverse of 3×4 affines (..., 3, 4), the 3×3 part by its cofactors (rows of the inverse:
    cross products of the columns over the determinant), as a shader inverts it."""
    c0, c1, c2 = m[..., :, 0], m[..., :, 1], m[..., :, 2]
    rows = np.stack([_cross(c1, c2), _cross(c2, c0), _cross(c0, c1)], axis=-2)
    det = np.sum(c0 * rows[..., 0, :], axis=-1)
    out = np.empty_like(m)
    out[..., :3] = rows / det[..., None, None]
    out[..., 3] = -np.einsum("...ij,...j->...i", out[..., :3], m[..., 3])
    return out


def quat_from_rotation(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) xyzw of rotation matrices (..., 3, 3) (Shepperd's method: the
    largest of w, x, y, z first, then the others from it, so no small square root divides)."""
    m00, m01, m02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    m10, m11, m12 = r[..., 1, 0], r[..., 1, 1], r[..., 1, 2]
    m20, m21, m22 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    one = r.dtype.type(1.0)
    tr = m00 + m11 + m22
    cases = [
        (np.sqrt(np.maximum(one + tr, 0)), (m21 - m12, m02 - m20, m10 - m01), 3),
        (np.sqrt(np.maximum(one + m00 - m11 - m22, 0)), (m01 + m10, m02 + m20, m21 - m12), 0),
        (np.sqrt(np.maximum(one + m11 - m00 - m22, 0)), (m01 + m10, m12 + m21, m02 - m20), 1),
        (np.sqrt(np.maximum(one + m22 - m00 - m11, 0)), (m02 + m20, m12 + m21, m10 - m01), 2),
    ]
    # the components each case computes: the big one (index k) as root / 2, the others as pair / (2 root)
    order = {3: (0, 1, 2), 0: (1, 2, 3), 1: (0, 2, 3), 2: (0, 1, 3)}
    pick = np.where(tr > 0, 0, np.where((m00 >= m11) & (m00 >= m22), 1, np.where(m11 >= m22, 2, 3)))
    q = np.zeros((*tr.shape, 4), r.dtype)
    for n, (root, pair, k) in enumerate(cases):
        sel = pick == n
        half = r.dtype.type(0.5)
        safe = np.where(sel, root, one)
        q[..., k] = np.where(sel, half * root, q[..., k])
        for comp, value in zip(order[k], pair, strict=True):
            q[..., comp] = np.where(sel, value * half / safe, q[..., comp])
    return _unit(q)


def split_rotation(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A 3×3 linear part (..., 3, 3) as R(q) · S: q (..., 4) the rotation of its column-normalised
    matrix (exact for rotation × per-axis scale, a TRS local), S = R(q)ᵀ · M the rest (that scale;
    a uniform one for lbs and dqs), so R(q) · S recomposes M within rounding whatever M is."""
    cols = m / np.linalg.norm(m, axis=-2, keepdims=True)
    q = quat_from_rotation(cols)
    r = np.moveaxis(rotation_components(np.moveaxis(q, -1, 0)), (0, 1), (-2, -1))
    return q, np.swapaxes(r, -1, -2) @ m


def quat_slerp(a: np.ndarray, b: np.ndarray, w) -> np.ndarray:
    """Slerp of unit quaternions (..., 4) on the short arc: b is sign-aligned to a; the angle is
    2·atan2(|a − b|, |a + b|) (accurate at small angles, where acos is not in float32); a plain
    lerp where the arc's sine vanishes; normalised."""
    dt = a.dtype
    w = dt.type(w)
    b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -b, b)
    # the angle between a and b on the 4-sphere (half the rotation angle between them)
    angle = dt.type(2.0) * np.arctan2(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))
    s = np.sin(angle)
    tiny = s < dt.type(1e-6)
    safe = np.where(tiny, dt.type(1.0), s)
    ka = np.where(tiny, dt.type(1.0) - w, np.sin((dt.type(1.0) - w) * angle) / safe)
    kb = np.where(tiny, w, np.sin(w * angle) / safe)
    return _unit(ka[..., None] * a + kb[..., None] * b)


def joint_texels(mode: str, deltas: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """Deltas D (..., B, 3, 4) in the mode's texels (..., B, T, 4), as the bake encodes them: lbs
    (D(p) − p, s), q with s the RMS column length and q ≥ 0 in w; dqs the real part q (w ≥ 0) and
    the dual ½ (t, 0) ⊗ q; matrix the rows [A | D(p) − p]."""
    dt = deltas.dtype
    a, c = deltas[..., :3], deltas[..., 3]
    p = np.asarray(pivots, dtype=dt)[: deltas.shape[-3]]
    if mode == "matrix":
        out = np.empty((*deltas.shape[:-2], 3, 4), dt)
        out[..., :3] = a
        out[..., 3] = np.einsum("...ij,...j->...i", a, p) + c - p
        return out
    s = np.sqrt(np.sum(a * a, axis=(-2, -1)) / dt.type(3.0))
    q = quat_from_rotation(a / s[..., None, None])
    q = np.where(q[..., 3:4] < 0, -q, q)
    out = np.empty((*deltas.shape[:-2], 2, 4), dt)
    if mode == "lbs":
        out[..., 0, :3] = np.einsum("...ij,...j->...i", a, p) + c - p
        out[..., 0, 3] = s
        out[..., 1, :] = q
    elif mode == "dqs":
        out[..., 0, :] = q
        tq = np.concatenate([c * dt.type(0.5), np.zeros((*c.shape[:-1], 1), dt)], axis=-1)
        out[..., 1, :] = quat_product(tq, q)
    else:
        raise ValueError(f"the {mode} mode has no bones to cross-fade")
    return out


def quat_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of quaternions (..., 4) xyzw."""
    av, aw, bv, bw = a[..., :3], a[..., 3:4], b[..., :3], b[..., 3:4]
    return np.concatenate(
        [aw * bv + bw * av + _cross(av, bv), aw * bw - np.sum(av * bv, -1, keepdims=True)], -1
    )


def blend_locals(skeleton: JointSkeleton, worlds_a: np.ndarray, worlds_b: np.ndarray, w) -> np.ndarray:
    """Worlds G (..., B, 3, 4) of two poses → the worlds of their joint-space blend by w: every
    bone's L = G_parent⁻¹ · G split as [R(q) S | t], q slerped, S and t lerped, composed again
    from the roots down (:data:`JointSkeleton.depth` orders it)."""
    dt = worlds_a.dtype
    w = dt.type(w)
    parents = skeleton.parents
    has = parents >= 0
    locals_ = []
    for g in (worlds_a, worlds_b):
        loc = g.copy()
        loc[..., has, :, :] = affine_product(affine_inverse(g[..., parents[has], :, :]), g[..., has, :, :])
        locals_.append(loc)
    (qa, sa), (qb, sb) = split_rotation(locals_[0][..., :3]), split_rotation(locals_[1][..., :3])
    q = quat_slerp(qa, qb, w)
    blended = np.empty_like(worlds_a)
    r = np.moveaxis(rotation_components(np.moveaxis(q, -1, 0)), (0, 1), (-2, -1))
    blended[..., :3] = r @ (sa + (sb - sa) * w)
    ta, tb = locals_[0][..., 3], locals_[1][..., 3]
    blended[..., 3] = ta + (tb - ta) * w
    out = blended.copy()
    for d in range(1, int(skeleton.depth.max(initial=0)) + 1):
        at = np.flatnonzero(skeleton.depth == d)
        out[..., at, :, :] = affine_product(out[..., parents[at], :, :], blended[..., at, :, :])
    return out


def joint_blend_texels(
    mode: str, skeleton: JointSkeleton, a: np.ndarray, b: np.ndarray, pivots: np.ndarray, w
) -> np.ndarray:
    """:func:`blend_poses` in joint space: two poses' texels (..., B, T, 4) → the texels of their
    joint-space blend by w, in the texels' dtype (see :func:`joint_pose_blend`)."""
    if not 0.0 <= float(w) <= 1.0:
        raise ValueError(f"a cross-fade's weight must lie in [0, 1], not {float(w):g}")
    if mode not in ("lbs", "matrix", "dqs"):
        raise ValueError("cross-fades need a bone mode (lbs, matrix, dqs)")
    count = len(skeleton.parents)
    if a.shape[-3] not in (count, count + 1) or len(pivots) < count:  # + 1: the root-motion slot
        raise ValueError(f"the skeleton has {count} bones, the bone texture {a.shape[-3]} slots")
    dt = a.dtype
    bind = skeleton.bind[:, :3].astype(dt)
    inverse = skeleton.inverse_bind[:, :3].astype(dt)
    worlds = [affine_product(pose_affines(mode, x[..., :count, :, :], pivots), bind) for x in (a, b)]
    deltas = affine_product(blend_locals(skeleton, *worlds, w), inverse)
    # slots past the bones (the root-motion curve) are no joints: they blend as the mesh-space fade does
    out = blend_poses(mode, a, b, w)
    out[..., :count, :, :] = joint_texels(mode, deltas, pivots)
    return out


def joint_pose_blend(
    texture: BoneTexture,
    skeleton: JointSkeleton,
    clip_a: int,
    t_a: float,
    clip_b: int,
    t_b: float,
    w: float,
    loop: bool = True,
    interpolate: bool = True,
) -> np.ndarray:
    """(B, T, 4) texels of every bone cross-faded in joint space from clip_a at t_a (w = 0) to
    clip_b at t_b (w = 1), as ``bv_pose_pass`` writes a fading instance's pose row: each pose as
    :meth:`BoneTexture.pose`, its deltas read as one influence reads them (:func:`pose_affines`),
    worlds G = D · bind, locals blended and composed (:func:`blend_locals`), D = G · bind⁻¹ in the
    bake's encoding (:func:`joint_texels`). ``skeleton`` : :func:`joint_skeleton` of the bake."""
    a = texture.pose(clip_a, t_a, loop=loop, interpolate=interpolate)
    b = texture.pose(clip_b, t_b, loop=loop, interpolate=interpolate)
    return joint_blend_texels(texture.layout.mode, skeleton, a, b, texture.pivots, w)


# --- rootmotion ---
# A bake made with ``--root-motion extract`` holds every bone's delta as R(t)⁻¹ · D(t): the
# character in place. R(t), the root motion, is a rigid motion of the ground plane (glTF is Y-up):
# a yaw ψ about +Y through the mesh origin, then a translation (x, 0, z). It is stored as
#   R(τ) = e(τ) + Δ · τ / period      (per component of (x, z, ψ))
# where Δ (metadata ``clips[].root_motion.displacement``) is the motion over one loop and e, the
# residual from that constant-velocity ramp, is texel 0 of slot ``root_motion.slot`` in every
# frame row, blended between frames like the bones' texels. e stays small even when a clip travels
# far, so float16 holds it finely.


def root_ramp_phase(clip: ClipRows, t, loop: bool, interpolate: bool = True):
    """(frame a, frame b, fraction u, phase τ / period) of the root curve at time t, as a shader
    computes them: the phase is (a + u) / (rate · period), a / (rate · period) without interpolation."""
    a, b, u = frame_position(clip, t, loop)
    if clip.frames < 2 or clip.period <= 0.0:
        return a, b, u, np.zeros(np.shape(a))
    f = a + (u if interpolate else 0.0)
    return a, b, u, f / (clip.rate * clip.period)


def root_motion(tex: BoneTexture, slot: int, displacement, clip: int, t, loop: bool = True, interpolate=True):
    """(x, z, yaw) of the root motion of ``clip`` at time t within its loop, in the texture's dtype.

    slot : ``root_motion.slot``; displacement : (3,) ``clips[clip].root_motion.displacement``.
    Looping: in the interval past an open clip's last frame the residual blends into frame 0's
    while the ramp reaches Δ, so the curve ends a loop at Δ with no snap back.
    """
    rows = tex.clips[clip]
    a, b, u, phase = root_ramp_phase(rows, t, loop, interpolate)
    dt = tex.image.dtype
    ea = tex.row_texels(rows.first_row + int(a))[slot, 0, :3]
    e = ea
    if interpolate:
        eb = tex.row_texels(rows.first_row + int(b))[slot, 0, :3]
        e = blend(tex.layout.mode, ea, eb, dt.type(u))
    return e + dt.type(phase) * np.asarray(displacement, dtype=dt)


def root_compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The root motion ``a ∘ b`` (b first, then a) of two (x, z, yaw) motions."""
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([a[0] + c * b[0] + s * b[1], a[1] - s * b[0] + c * b[1], a[2] + b[2]], dtype=a.dtype)


def root_loops(displacement, loops: int) -> np.ndarray:
    """Δ composed ``loops`` times (``loops`` ≥ 0): where loop number ``loops`` starts. Without
    yaw this is ``loops × Δ``; with yaw the loops walk a circle."""
    out = np.zeros(3)
    step = np.asarray(displacement, dtype=np.float64)
    n = int(loops)
    while n > 0:  # by squaring: exact for yaw-free motion, log2(loops) compositions otherwise
        if n & 1:
            out = root_compose(out, step)
        step = root_compose(step, step)
        n >>= 1
    return out


def root_apply(motion: np.ndarray, points: np.ndarray, translate: bool = True) -> np.ndarray:
    """Points (..., 3) moved by the root motion (x, z, yaw): Ry(yaw) p + (x, 0, z) (directions
    with translate=False)."""
    c, s = np.cos(motion[2]), np.sin(motion[2])
    px, py, pz = points[..., 0], points[..., 1], points[..., 2]
    out = np.stack([c * px + s * pz, py, -s * px + c * pz], axis=-1)
    if translate:
        out[..., 0] += motion[0]
        out[..., 2] += motion[1]
    return out.astype(points.dtype)


def evaluate_root_motion(
    files,
    clip: int,
    t: float,
    loop: bool = True,
    interpolate: bool = True,
    normals: bool = False,
    skinners: Mapping = SPEC_SKINNERS,
) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`evaluate` with the extracted root motion added back: what an engine draws when it
    moves the instance by the curve. Looping adds Δ once per completed loop (:func:`root_loops`),
    so a walker keeps walking; a bake without extracted root motion is returned as evaluate gives it.
    """
    pos, nrm = evaluate(
        files, clip, t, loop=loop, interpolate=interpolate, normals=normals, skinners=skinners
    )
    rm = files.meta.get("root_motion") or {}
    if rm.get("mode") != "extract":
        return pos, nrm
    disp = files.meta["clips"][clip]["root_motion"]["displacement"]
    motion = root_motion(files.texture, rm["slot"], disp, clip, t, loop, interpolate).astype(np.float64)
    rows = files.texture.clips[clip]
    if loop and rows.frames > 1 and rows.period > 0.0:
        motion = root_compose(root_loops(disp, int(np.floor(t / rows.period))), motion)
    pos = root_apply(motion, pos.astype(np.float64)).astype(np.float32)
    if nrm is not None:
        nrm = root_apply(motion, nrm.astype(np.float64), translate=False).astype(np.float32)
    return pos, nrm


# --- influencelod ---

#: The influence counts a shader can be built for (``BV_INFLUENCES``).
INFLUENCE_LODS = (4, 2, 1)


def keep_influences(bones: np.ndarray, weights: np.ndarray, k: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Influence LOD: the strongest ``k`` of the unpacked influences, renormalised to sum 1, as the
    shaders built with ``BV_INFLUENCES k`` do.

    bones, weights : (V, 4) from :func:`unpack_influences` → (V, k) each. The bake stores the
    influences strongest first (the quantised weights are non-increasing), so the strongest k are
    the first k. Renormalising divides by their sum accumulated left to right in the weights' dtype
    (w0 + w1 + …), as a shader's loop does; k = 4 keeps the decoded weights untouched (they sum to 1
    by construction of w3).
    """
    if k not in INFLUENCE_LODS:
        raise ValueError(f"influences must be one of {INFLUENCE_LODS}, not {k}")
    if k == 4:
        return bones, weights
    kept = weights[:, 0].copy()
    for i in range(1, k):
        kept += weights[:, i]
    return bones[:, :k], weights[:, :k] / kept[:, None]


# --- motionvectors ---


def evaluate_motion(
    files,
    clip: int,
    t: float,
    dt: float,
    loop: bool = True,
    interpolate: bool = True,
    skinners: Mapping = SPEC_SKINNERS,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (V, 3) float32 at time t and at the previous frame's time t − dt, for motion
    vectors (TAA, TSR, motion blur): the decoder at each time, nothing else.

    The previous time plays like any other: looping wraps it modulo the period (t − dt < 0 lands
    at the end of the loop), clamping holds it at the clip's ends. The shaders' bv_skin_motion
    shares the influence unpacking, the pivots and, when both times fall in the same frame
    interval, the texel fetches; the result is this.
    """
    now, _ = evaluate(files, clip, t, loop=loop, interpolate=interpolate, skinners=skinners)
    previous, _ = evaluate(files, clip, t - dt, loop=loop, interpolate=interpolate, skinners=skinners)
    return now, previous
