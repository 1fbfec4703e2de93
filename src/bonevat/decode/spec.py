"""The numpy decoder: the executable specification of what every shader computes.

It reads only what a bake wrote (texture texels, packed vertex attributes, metadata) and does the
shader's arithmetic in the dtype it is given: float32 inputs reproduce a GPU, float64 inputs
isolate the encoding from rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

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

    first_row : texture row of frame 0; frames : count; rate : frames per second
    duration : seconds from the first frame to the last
    period : seconds of one loop: the duration when the last pose repeats the first (a closed
        clip), else one frame longer, the extra interval blending the last frame into the first
    """

    first_row: int
    frames: int
    rate: float
    duration: float
    period: float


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
    f = local * clip.rate
    if not loop:  # held at the end: the last frame itself, not duration × rate rounded below it
        f = np.where(t < clip.duration, f, float(last))
    a = np.minimum(np.floor(f), last).astype(np.int64)
    u = np.minimum(f - a, 1.0)
    b = np.where(a < last, a + 1, 0 if loop else last)
    return a, b, u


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


#: The skinning function of each mode, all with the signature of :func:`skin_lbs` (the end of this
#: module puts in their fast equivalents, the same numbers bit for bit: see "fastdecode").
SKINNERS = {"lbs": skin_lbs, "matrix": skin_matrix, "dqs": skin_dqs, "vertex": skin_vertex}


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
) -> tuple[np.ndarray, np.ndarray | None]:
    """Skinned positions (V, 3) float32 of every encoded vertex, meshes in metadata order, at
    time t (seconds from the clip's start), and the normals (V, 3) when asked.

    influences : 4, 2 or 1, the shaders' ``BV_INFLUENCES`` (see :func:`keep_influences`).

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
            pos, nrm = SKINNERS[tex.layout.mode](p.positions, nrm_in, bones, w, texels, tex.pivots)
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
) -> tuple[np.ndarray, np.ndarray | None]:
    """Skinned positions (and normals) of every encoded vertex cross-faded from clip_a at t_a to
    clip_b at t_b by w, as :func:`evaluate` (bone modes only: the vertex baseline has no bones)."""
    if files.texture.layout.mode not in ("lbs", "matrix", "dqs"):
        raise ValueError("cross-fades need a bone mode (lbs, matrix, dqs)")
    texels = pose_blend(files.texture, clip_a, t_a, clip_b, t_b, w, loop=loop, interpolate=interpolate)
    return evaluate(files, clip_a, t_a, loop=loop, interpolate=interpolate, normals=normals, texels=texels)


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
    files, clip: int, t: float, loop: bool = True, interpolate: bool = True, normals: bool = False
) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`evaluate` with the extracted root motion added back: what an engine draws when it
    moves the instance by the curve. Looping adds Δ once per completed loop (:func:`root_loops`),
    so a walker keeps walking; a bake without extracted root motion is returned as evaluate gives it.
    """
    pos, nrm = evaluate(files, clip, t, loop=loop, interpolate=interpolate, normals=normals)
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
    files, clip: int, t: float, dt: float, loop: bool = True, interpolate: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (V, 3) float32 at time t and at the previous frame's time t − dt, for motion
    vectors (TAA, TSR, motion blur): the decoder at each time, nothing else.

    The previous time plays like any other: looping wraps it modulo the period (t − dt < 0 lands
    at the end of the loop), clamping holds it at the clip's ends. The shaders' bv_skin_motion
    shares the influence unpacking, the pivots and, when both times fall in the same frame
    interval, the texel fetches; the result is this.
    """
    now, _ = evaluate(files, clip, t, loop=loop, interpolate=interpolate)
    previous, _ = evaluate(files, clip, t - dt, loop=loop, interpolate=interpolate)
    return now, previous


# --- fastdecode ---
# The skinners above are the specification, written for clarity. Those below compute the same
# numbers, bit for bit (tests/test_fastdecode.py), 2–4× faster (docs/benchmarks.md), for the same arguments:
# the same operations in the same order on the same dtype, rearranged only in memory. Each bone's
# per-frame values are gathered once per (vertex, influence) from a table of the bones' rows, every
# component is a contiguous (frames, influences, vertices) array, vectors are handled component by
# component (no small trailing axes, no np.stack), and the vertices go in blocks whose arrays stay
# in the CPU's cache. What is exact to rearrange: a gather commutes with elementwise arithmetic
# (pivot + D(p) − p is formed per bone, then gathered), and a sum over the influences is the left
# to right sum w0·m0 + w1·m1 + w2·m2 + w3·m3 that np.sum over that axis and the shaders' loop do.

#: Frames the fast skinners take at once, and the (frames × influences × vertices) elements of a
#: block's arrays (256 KiB of float32): a block's temporaries stay in the CPU's cache.
FAST_FRAMES = 8
FAST_ELEMENTS = 65536


def _fast(core):
    """A fast skinner with :func:`skin_lbs`' signature from ``core(positions, normals, bones,
    weights, texels (F, B, T, 4), pivots, block) → (F, V, 3) arrays``: the texels' leading axes are
    flattened into F frames (1 if none), taken FAST_FRAMES at a time, and given back their shape."""

    def skin(positions, normals, bones, weights, texels, pivots=None):
        lead = texels.shape[:-3]
        tx = texels.reshape((-1, *texels.shape[-3:]))
        block = max(256, FAST_ELEMENTS // max(min(len(tx), FAST_FRAMES) * bones.shape[1], 1))
        parts = [
            core(positions, normals, bones, weights, tx[f : f + FAST_FRAMES], pivots, block)
            for f in range(0, len(tx), FAST_FRAMES)
        ] or [(np.empty((0, len(positions), 3), texels.dtype),) * 2]  # no frames at all
        shape = (*lead, len(positions), 3)
        pos = np.concatenate([p for p, _ in parts]).reshape(shape)
        nrm = None if normals is None else np.concatenate([n for _, n in parts]).reshape(shape)
        return pos, nrm

    skin.__doc__ = core.__doc__
    return skin


def _bone_table(parts: list[np.ndarray]) -> np.ndarray:
    """Per-bone components (F, B) each → one contiguous row per component: (C, F · B)."""
    return np.ascontiguousarray(np.stack(parts).reshape(len(parts), -1))


class _Gather:
    """The components of a bone table (C, F · B) for (K, n) bone indices in every frame →
    (C, F, K, n): a contiguous (F, K, n) array per component, written into one buffer kept for the
    whole call. Bone indices are checked once, so the gathers can skip the check (mode="clip")."""

    def __init__(self, table: np.ndarray, frames: int, bones: np.ndarray, block: int):
        nb = table.shape[1] // frames
        if bones.size and (bones.min() < 0 or bones.max() >= nb):
            raise IndexError(f"bone indices must lie in [0, {nb})")
        self.table, self.frames = table, frames
        self.comps = np.empty((len(table), frames * bones.shape[1] * block), table.dtype)
        self.offsets = np.arange(frames)[:, None, None] * nb

    def __call__(self, bt: np.ndarray) -> np.ndarray:
        idx = (self.offsets + bt[None]).reshape(-1)
        comps = self.comps[:, : len(idx)]
        for row, out in zip(self.table, comps, strict=True):
            np.take(row, idx, out=out, mode="clip")
        return comps.reshape((len(comps), self.frames, *bt.shape))


def _cross3(ax, ay, az, bx, by, bz):
    """a × b by components: (ay bz − az by, az bx − ax bz, ax by − ay bx), as :func:`_cross`."""
    x = ay * bz
    x -= az * by
    y = az * bx
    y -= ax * bz
    z = ax * by
    z -= ay * bx
    return x, y, z


def _rotate3(qx, qy, qz, qw, vx, vy, vz):
    """:func:`quat_rotate` by components: t = 2 (q.xyz × v), v' = (v + w t) + q.xyz × t (in place
    where it can: a + b = b + a exactly, so w t + v is v + w t)."""
    t = _cross3(qx, qy, qz, vx, vy, vz)
    for c in t:
        c *= 2.0
    out = []
    for tc, vc, cc in zip(t, (vx, vy, vz), _cross3(qx, qy, qz, *t), strict=True):
        r = qw * tc
        r += vc
        r += cc
        out.append(r)
    return out


def _weighted_sum(w: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Σ_k w_k m_k over the influences, left to right as np.sum does: w (K, n) or (F, K, n),
    m (F, K, n) → (F, n)."""
    acc = w[..., 0, :] * m[:, 0]
    for k in range(1, m.shape[1]):
        acc += w[..., k, :] * m[:, k]
    return acc


def _blocks(n: int, block: int):
    return (slice(v0, min(n, v0 + block)) for v0 in range(0, n, block))


def _lbs_core(positions, normals, bones, weights, tx, pivots, block):
    """:func:`skin_lbs`, the same numbers, faster (see the section's head)."""
    dt = tx.dtype
    q = tx[:, :, 1, :]
    q = q / np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    piv = pivots.astype(dt)
    slots = np.zeros((tx.shape[1], 3), dt)  # texture slots past the pivots' (root motion) get 0:
    slots[: len(piv)] = piv[: tx.shape[1]]  # skinning never reads them (piv[bt] below checks)
    moved = slots + tx[:, :, 0, :3]  # p + (D(p) − p) per bone, as the spec adds them per influence
    table = _bone_table([q[..., i] for i in range(4)] + [moved[..., i] for i in range(3)] + [tx[:, :, 0, 3]])
    gather = _Gather(table, len(tx), bones, block)
    pos_in, w_in = positions.astype(dt), weights.astype(dt)
    nrm_in = None if normals is None else normals.astype(dt)
    pos = np.empty((len(tx), len(positions), 3), dt)
    nrm = None if normals is None else np.empty_like(pos)
    for vs in _blocks(len(positions), block):
        bt, w = bones[vs].T, w_in[vs].T  # (K, n)
        qx, qy, qz, qw, mx, my, mz, s = gather(bt)  # (F, K, n) each
        p = pos_in[vs]
        local = [p[:, i] - piv[bt, i] for i in range(3)]  # v − p, (K, n): the same in every frame
        rot = _rotate3(qx, qy, qz, qw, *local)
        for i, m in enumerate((mx, my, mz)):
            r = rot[i]
            r *= s  # s · rotate(q, v − p), then + (p + D(p) − p)
            r += m
            pos[:, vs, i] = _weighted_sum(w, r)
        if nrm is not None:
            n = nrm_in[vs]
            rot = _rotate3(qx, qy, qz, qw, n[:, 0], n[:, 1], n[:, 2])
            for i in range(3):
                nrm[:, vs, i] = _weighted_sum(w, rot[i])
    return pos, (None if nrm is None else _unit(nrm))


def _matrix_core(positions, normals, bones, weights, tx, pivots, block):
    """:func:`skin_matrix`, the same numbers, faster (see the section's head)."""
    dt = tx.dtype
    table = _bone_table([tx[:, :, i, j] for i in range(3) for j in range(4)])  # rows [A | D(p) − p]
    gather = _Gather(table, len(tx), bones, block)
    piv = pivots.astype(dt)
    pos_in, w_in = positions.astype(dt), weights.astype(dt)
    nrm_in = None if normals is None else normals.astype(dt)
    pos = np.empty((len(tx), len(positions), 3), dt)
    nrm = None if normals is None else np.empty_like(pos)
    for vs in _blocks(len(positions), block):
        bt, w = bones[vs].T, w_in[vs].T  # (K, n)
        m = gather(bt).reshape((3, 4, len(tx), *bt.shape))  # m[i, j] : (F, K, n)
        p = pos_in[vs]
        pb = [piv[bt, i] for i in range(3)]
        lx, ly, lz = (p[:, i] - pb[i] for i in range(3))  # v − p
        for i in range(3):  # row i of A (v − p), then + p, then + (D(p) − p)
            pos[:, vs, i] = _weighted_sum(w, m[i, 0] * lx + m[i, 1] * ly + m[i, 2] * lz + pb[i] + m[i, 3])
        if nrm is not None:
            n = nrm_in[vs]
            for i in range(3):
                nrm[:, vs, i] = _weighted_sum(w, m[i, 0] * n[:, 0] + m[i, 1] * n[:, 1] + m[i, 2] * n[:, 2])
    return pos, (None if nrm is None else _unit(nrm))


def _dqs_core(positions, normals, bones, weights, tx, pivots, block):
    """:func:`skin_dqs`, the same numbers, faster (see the section's head)."""
    dt = tx.dtype
    table = _bone_table([tx[:, :, i, j] for i in range(2) for j in range(4)])  # real, dual
    gather = _Gather(table, len(tx), bones, block)
    w_in = weights.astype(dt)
    br = np.empty((4, len(tx), len(positions)), dt)  # the blended real part by components
    bd = np.empty_like(br)  # and the dual part
    for vs in _blocks(len(positions), block):
        bt, w = bones[vs].T, w_in[vs].T  # (K, n)
        g = gather(bt)  # real xyzw, dual xyzw : (F, K, n) each
        dot = g[0] * g[0][:, :1] + g[1] * g[1][:, :1] + g[2] * g[2][:, :1] + g[3] * g[3][:, :1]
        ws = w * np.where(dot < 0, -1.0, 1.0).astype(dt)  # the antipodality fix
        for c in range(4):
            br[c, :, vs] = _weighted_sum(ws, g[c])
            bd[c, :, vs] = _weighted_sum(ws, g[4 + c])
    inv = 1.0 / np.sqrt(br[0] * br[0] + br[1] * br[1] + br[2] * br[2] + br[3] * br[3])
    br, bd = br * inv, bd * inv
    rv, dv = br[:3], bd[:3]
    cross = _cross3(*rv, *dv)
    p = positions.astype(dt)
    rot = _rotate3(*br, p[:, 0], p[:, 1], p[:, 2])
    pos = np.empty((len(tx), len(positions), 3), dt)
    for i in range(3):  # rotate(real, v) + 2 (w_r d − w_d r + r × d)
        pos[..., i] = rot[i] + 2.0 * (br[3] * dv[i] - bd[3] * rv[i] + cross[i])
    nrm = None
    if normals is not None:
        n = normals.astype(dt)
        nrm = np.stack(_rotate3(*br, n[:, 0], n[:, 1], n[:, 2]), axis=-1)
    return pos, nrm


skin_lbs_fast = _fast(_lbs_core)
_matrix_fast32 = _fast(_matrix_core)


def skin_matrix_fast(positions, normals, bones, weights, texels, pivots):
    """:func:`skin_matrix`, the same numbers, faster in float32. In float64 it is skin_matrix:
    numpy's float64 einsum sums a row's three products as (a0 + a2) + a1, where its float32 one,
    the shaders and the fast path go left to right, so only the spec itself gives its bits there
    (verify's float64 states stay the same to the last digit)."""
    if texels.dtype != np.float32:
        return skin_matrix(positions, normals, bones, weights, texels, pivots)
    return _matrix_fast32(positions, normals, bones, weights, texels, pivots)


skin_dqs_fast = _fast(_dqs_core)

#: The specification's skinners by mode (skin_lbs, skin_matrix, skin_dqs, skin_vertex) and the fast
#: ones, equal to them bit for bit (tests/test_fastdecode.py); SKINNERS, what evaluate and verify
#: call, holds the fast ones.
SPEC_SKINNERS = dict(SKINNERS)
FAST_SKINNERS = {
    "lbs": skin_lbs_fast,
    "matrix": skin_matrix_fast,
    "dqs": skin_dqs_fast,
    "vertex": skin_vertex,
}
SKINNERS.update(FAST_SKINNERS)


# --- linear skinners ---
# lbs and matrix skins are linear in one 3×4 matrix [A | c] per bone and frame (bone_affines): the
# vertex's position is Σ_k w_k (A_k v + c_k). The skinners below decode every bone's matrix once per
# frame (B × F work, in the texels' dtype: float32 texels give float32 arithmetic, as on a GPU),
# then blend all vertices and frames in BLAS products of the vertices' weight ⊗ [v; 1] rows
# (weight_rows) with the stacked matrices of the bones they use (vertex_blocks). They evaluate the
# specification's expression in another order, so they equal it within float rounding, not bit for
# bit: the bound is derived in tests/test_fastdecode.py.

#: Bones per block of vertices: a block's product has 4 columns per bone of the union of its
#: vertices' bones, so a cap keeps the dense product near the sparse work (16 weighted terms per
#: vertex) while blocks stay large enough for BLAS to pay. Measured against 16 (CPU time, one BLAS
#: thread, medians of 3): the lbs and matrix decoders 1.18–1.19× faster on bench_verify's
#: neighbouring bones, verify 1.14–1.16× (BrainStem-sized, Soldier), the bake's accuracy pass the
#: same (Soldier 1.04×): Soldier's blocks are then 22 instead of 6, at 1.55 columns per used
#: column instead of 3.4.
BLOCK_BONES = 6
#: Vertices per block at most (a block's product holds rows × 3 × frames values per kind).
BLOCK_ROWS = 4096


def vertex_blocks(bones: np.ndarray, weights: np.ndarray, cap: int = BLOCK_BONES, rows: int = BLOCK_ROWS):
    """Blocks of vertices that share few bones: [(vertex indices (n,), bones (U,) sorted)], every
    vertex in exactly one. Vertices are grouped by their first (strongest) bone, and consecutive
    groups merge while the union of their bones with weight stays within ``cap`` bones and ``rows``
    vertices (one group over the cap is a block of its own)."""
    order = np.lexsort(bones.T[::-1]) if bones.size else np.arange(len(bones))
    first = bones[order, 0] if bones.size else np.zeros(len(bones), dtype=np.int64)
    cuts = np.flatnonzero(np.diff(first)) + 1
    out: list[tuple[np.ndarray, np.ndarray]] = []
    cur: list[np.ndarray] = []
    union = np.empty(0, dtype=np.int64)
    for group in np.split(order, cuts) if len(order) else []:
        used = np.unique(bones[group][weights[group] != 0]).astype(np.int64)
        merged = np.union1d(union, used)
        size = sum(len(g) for g in cur) + len(group)
        if cur and (len(merged) > cap or size > rows):
            out.append((np.concatenate(cur), union))
            cur, merged = [], used
        cur.append(group)
        union = merged
    if cur:
        out.append((np.concatenate(cur), union))
    return out


def weight_rows(
    vectors: np.ndarray, bones: np.ndarray, weights: np.ndarray, used: np.ndarray, homogeneous: bool = True
) -> np.ndarray:
    """(n, 4U) rows X with X[v, 4u + j] = Σ_k [bones[v, k] = used[u]] weights[v, k] · (v, 1)_j, in
    the dtype of ``vectors``: the skin of these vertices by per-bone 3×4 matrices M is X @ M[used]
    (each bone's M^T stacked). homogeneous=False: (n, 3U) rows of w · n for directions (3×3 parts).
    Influences of zero weight add nothing (their bone need not be in ``used``)."""
    n, dt = len(vectors), vectors.dtype
    width = 4 if homogeneous else 3
    x = np.zeros((n, len(used), width), dt)
    vec = np.concatenate([vectors, np.ones((n, 1), dt)], axis=1) if homogeneous else vectors
    slot = np.minimum(np.searchsorted(used, bones), max(len(used) - 1, 0))
    w = weights.astype(dt)
    for k in range(bones.shape[1]):
        live = np.flatnonzero(w[:, k] != 0)
        np.add.at(x, (live, slot[live, k]), w[live, k, None] * vec[live])
    return x.reshape(n, width * len(used))


class _BlockCache:
    """The blocks and weight rows of the last few vertex sets skinned (verify skins each mesh many
    times, a chunk of times at a time), as ``build`` makes them (the linear skinners' blocks, or
    the dqs skinner's :class:`DqsBlocks`): recomputed only when the arrays' contents change. At most
    ``size`` entries and ``max_bytes`` of arrays (the newest entry always stays). The entry list is
    replaced, never changed in place, so threads may share it: a race only builds an entry twice."""

    def __init__(self, size: int = 16, max_bytes: int = 256 << 20, build=None):
        self.size = size
        self.max_bytes = max_bytes  # the newest entry stays whatever its size
        #: (positions, normals, bones, weights, dtype) → the entry's value (the linear blocks by default)
        self.build = build or _linear_blocks
        self.entries: list[tuple[tuple, np.dtype, object]] = []

    def get(self, positions, normals, bones, weights, dtype) -> list:
        key = (positions, normals, bones, weights)
        for ent_key, ent_dtype, blocks in self.entries:
            if ent_dtype == dtype and all(
                (a is None and b is None)
                or (a is not None and b is not None and a.shape == b.shape and np.array_equal(a, b))
                for a, b in zip(ent_key, key, strict=True)
            ):
                return blocks
        blocks = self.build(positions, normals, bones, weights, dtype)
        copies = tuple(None if a is None else np.array(a, copy=True) for a in key)
        kept, total = [], 0
        for entry in [(copies, dtype, blocks), *self.entries][: self.size]:
            total += sum(a.nbytes for a in entry[0] if a is not None) + _nbytes(entry[2])
            if kept and total > self.max_bytes:
                break
            kept.append(entry)
        self.entries = kept
        return blocks


def _linear_blocks(positions, normals, bones, weights, dtype) -> list:
    """[(rows, used bones, weight rows of positions, of normals or None)] of every vertex block."""
    pos = positions.astype(dtype)
    nrm = None if normals is None else normals.astype(dtype)
    blocks = []
    for rows, used in vertex_blocks(bones, weights):
        x = weight_rows(pos[rows], bones[rows], weights[rows], used)
        xn = None if nrm is None else weight_rows(nrm[rows], bones[rows], weights[rows], used, False)
        blocks.append((rows, used, x, xn))
    return blocks


def _nbytes(value) -> int:
    """Bytes of the arrays in a cache entry's value (arrays, lists, tuples, dataclasses of them)."""
    if isinstance(value, np.ndarray):
        return value.nbytes
    if isinstance(value, (list, tuple)):
        return sum(_nbytes(v) for v in value)
    if hasattr(value, "__dataclass_fields__"):
        return sum(_nbytes(getattr(value, k)) for k in value.__dataclass_fields__)
    return 0


_BLOCKS = _BlockCache()


def _affine_table(parts: np.ndarray) -> np.ndarray:
    """Per-bone components (R, C, F, B) → (B, C, R · F): bone b's rows on the vector side, columns
    by output coordinate then frame."""
    r, c, f, b = parts.shape
    return np.ascontiguousarray(parts.transpose(3, 1, 0, 2)).reshape(b, c, r * f)


def _blend_linear(blocks, tables: list[np.ndarray], which: int, outs: list[np.ndarray]) -> None:
    """outs[k] (F, V, 3) ← every block's product with tables[k] (B, C, 3F), all tables in one
    product per block: which 2 is the weight rows of positions, 3 of normals. The blocks' vertices
    are written in block order into contiguous ranges, then put back in vertex order once."""
    f = outs[0].shape[0]
    width = 3 * f
    perm = np.concatenate([blk[0] for blk in blocks]) if blocks else np.zeros(0, dtype=np.int64)
    ordered = bool(np.all(perm[1:] > perm[:-1]))  # a permutation in order: the identity
    dest = outs if ordered else [np.empty_like(o) for o in outs]
    start = 0
    for blk in blocks:
        rows, used, x = blk[0], blk[1], blk[which]
        n = len(rows)
        at = slice(start, start + n)
        if not len(used):
            for o in dest:
                o[:, at] = 0.0
            start += n
            continue
        cols = [t[used].reshape(x.shape[1], width) for t in tables]
        y = x @ (cols[0] if len(cols) == 1 else np.concatenate(cols, axis=1))
        for k, o in enumerate(dest):
            o[:, at] = y[:, k * width : (k + 1) * width].reshape(n, 3, f).transpose(2, 0, 1)
        start += n
    if not ordered:
        inv = np.empty_like(perm)
        inv[perm] = np.arange(len(perm))
        for o, d in zip(outs, dest, strict=True):
            np.take(d, inv, axis=1, out=o)


def blend_components(
    positions: np.ndarray,
    bones: np.ndarray,
    weights: np.ndarray,
    comps: list[np.ndarray],
    normals: np.ndarray | None = None,
    normal_comps: np.ndarray | None = None,
) -> tuple[list[np.ndarray], np.ndarray | None]:
    """Σ_k w_k (A_k v + c_k) for several sets of per-bone matrices at once, in one product per
    block of vertices: comps [(3, 4, F, B)] component-major (see :func:`affine_components`), all in
    one dtype → [(F, V, 3)]; with normals and normal_comps (3, 3, F, B), Σ_k w_k N_k n (F, V, 3),
    not normalised."""
    dt = comps[0].dtype
    f = comps[0].shape[2]
    outs = [np.empty((f, len(positions), 3), dt) for _ in comps]
    nrm = None if normals is None else np.empty((f, len(positions), 3), dt)
    if f and len(positions):
        blocks = _BLOCKS.get(positions, normals, bones, weights, dt)
        _blend_linear(blocks, [_affine_table(c) for c in comps], 2, outs)
        if nrm is not None:
            _blend_linear(blocks, [_affine_table(normal_comps)], 3, [nrm])
    return outs, nrm


#: The linear skinners' products cost Σ over blocks of vertices × bones used, the gathers vertices ×
#: influences: past this ratio (vertices that share few bones, e.g. influences drawn at random from
#: a large skeleton) SKINNERS hands the call to the fast gathers, which then do less work.
LINEAR_DENSITY_LIMIT = 4.5


def _linear(mode: str):
    def skin(positions, normals, bones, weights, texels, pivots):
        dt = texels.dtype
        lead = texels.shape[:-3]
        tx = texels.reshape((-1, *texels.shape[-3:]))
        piv = np.asarray(pivots)
        limit = min(tx.shape[1], len(piv))
        if bones.size and (bones.min() < 0 or bones.max() >= limit):
            raise IndexError(f"bone indices must lie in [0, {limit})")
        shape = (*lead, len(positions), 3)
        pos = np.empty((len(tx), len(positions), 3), dt)
        nrm = None if normals is None else np.empty_like(pos)
        if len(tx) and len(positions):
            blocks = _BLOCKS.get(positions, normals, bones, weights, dt)
            dense = sum(len(blk[0]) * len(blk[1]) for blk in blocks) / max(bones.size, 1)
            if dense > LINEAR_DENSITY_LIMIT:  # vertices share few bones: the gathers do less work
                return FAST_SKINNERS[mode](positions, normals, bones, weights, texels, pivots)
            comps = affine_components(mode, tx[:, :limit], piv[:limit], dtype=dt)  # (3, 4, F, B)
            _blend_linear(blocks, [_affine_table(comps)], 2, [pos])
            if nrm is not None:
                if mode == "lbs":  # normals turn by the rotation alone
                    lin = rotation_components(np.moveaxis(tx[:, :limit, 1, :], -1, 0))
                else:
                    lin = comps[:, :3]
                _blend_linear(blocks, [_affine_table(lin)], 3, [nrm])
                x, y, z = nrm[..., 0], nrm[..., 1], nrm[..., 2]
                length = np.sqrt(x * x + y * y + z * z)  # _unit's, without np.linalg.norm's passes
                nrm /= np.maximum(length, dt.type(1e-30))[..., None]
        return pos.reshape(shape), (None if nrm is None else nrm.reshape(shape))

    spec = {"lbs": skin_lbs, "matrix": skin_matrix}[mode]
    skin.__name__ = f"skin_{mode}_linear"
    skin.__doc__ = (
        f":func:`{spec.__name__}` as products of per-bone matrices (see the section's head): the same"
        " result within float rounding."
    )
    return skin


skin_lbs_linear = _linear("lbs")
skin_matrix_linear = _linear("matrix")


# --- linear dqs ---
# The dqs blend Σ_k s_k w_k (r_k, d_k) is linear in each bone's dual quaternion (8 numbers) but for
# the antipodality sign s_k = −1 where r_k · r_first < 0 (r_first the real part of the vertex's first
# influence, whatever its weight), else 1: a sign per frame of the pair (first bone, bone). Vertices
# grouped by their first bone (dqs_blocks) share it, so a block's blend is one BLAS product of its
# weight columns with the bones' dual quaternions, each column flipped per frame by its pair's sign.
# The sign is decided on the same dot product, formed in the same order in the texels' dtype, as the
# specification's (x_k x_first + y_k y_first + z_k z_first + w_k w_first, left to right, as its np.sum
# over the 4 components adds them), so every vertex takes the specification's signs bit for bit;
# the rest is the same expression in another order, normalisation folded into one factor 2 / |r|²
# (see _dqs_apply). The result equals skin_dqs within the float rounding bound derived in
# tests/test_fastdecode.py.

#: Vertices per dqs block at most; the blend and the per-vertex tail run over tiles of consecutive
#: blocks of about DQS_TILE_ELEMENTS frames × vertices, which stay in the CPU's cache.
DQS_BLOCK_ROWS = 1024
DQS_TILE_ELEMENTS = 65536
#: Frames a linear dqs call blends at once (its signed table and tiles scale with them).
DQS_FRAMES = 16


@dataclass
class DqsBlocks:
    """Vertices grouped by their first bone, for :func:`skin_dqs_linear`.

    perm : (V,) vertex indices in block order (identity: it is 0, 1, …; inverse undoes it);
    pair_ref, pair_bone : (P,) the (first bone, bone) pair of every weight column, blocks' columns
    consecutive; blocks : [(first vertex in block order, vertex count, first column, column count,
    weights (U, n))], weights[u, j] the summed weight that block vertex j gives bone
    pair_bone[first column + u]; positions, normals : (3, V) by component in block order (normals
    None); density : Σ block vertices × columns over vertices × influences (the products' work
    over the gathers')."""

    perm: np.ndarray
    identity: bool
    inverse: np.ndarray
    pair_ref: np.ndarray
    pair_bone: np.ndarray
    blocks: list
    positions: np.ndarray
    normals: np.ndarray | None
    density: float


def dqs_blocks(positions, normals, bones, weights, dtype, rows: int = DQS_BLOCK_ROWS) -> DqsBlocks:
    """:class:`DqsBlocks` of these vertices: one block per first bone (split every ``rows``
    vertices), its columns the bones its vertices weight (zero weights add nothing)."""
    n = len(bones)
    first = bones[:, 0] if bones.size else np.zeros(n, dtype=np.int64)
    perm = np.argsort(first, kind="stable")
    cuts = np.flatnonzero(np.diff(first[perm])) + 1
    w = weights.astype(dtype)
    refs, cols, blocks = [], [], []
    start = ncol = 0
    for group in np.split(perm, cuts) if n else []:
        for at in range(0, len(group), rows):
            sel = group[at : at + rows]
            b, ws = bones[sel], w[sel]
            used = np.unique(b[ws != 0]).astype(np.int64)
            x = np.zeros((len(used), len(sel)), dtype)
            slot = np.minimum(np.searchsorted(used, b), max(len(used) - 1, 0))
            for k in range(b.shape[1]):  # one entry per vertex for each k: no repeated index
                live = np.flatnonzero(ws[:, k] != 0)
                x[slot[live, k], live] += ws[live, k]
            refs.append(np.full(len(used), first[sel[0]], dtype=np.int64))
            cols.append(used)
            blocks.append((start, len(sel), ncol, len(used), x))
            start += len(sel)
            ncol += len(used)
    empty = np.zeros(0, dtype=np.int64)
    pos = np.ascontiguousarray(positions.astype(dtype)[perm].T)
    nrm = None if normals is None else np.ascontiguousarray(normals.astype(dtype)[perm].T)
    work = sum(cnt * u for _, cnt, _, u, _ in blocks)
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(n)
    return DqsBlocks(
        perm,
        bool(np.all(perm[1:] > perm[:-1])),
        inverse,
        np.concatenate(refs) if refs else empty,
        np.concatenate(cols) if cols else empty,
        blocks,
        pos,
        nrm,
        work / max(bones.size, 1),
    )


_DQS_BLOCKS = _BlockCache(build=dqs_blocks)


def _dqs_apply(b: np.ndarray, v: np.ndarray, n: np.ndarray | None, pos: np.ndarray, nrm) -> None:
    """The rigid motion of unnormalised blended dual quaternions b (8, F, m) (real xyzw, dual xyzw)
    applied to positions v (3, m) into pos (3, F, m) by component, and normals n (3, m) into nrm.

    With r̂ = r / |r|, d̂ = d / |r| and s = 2 / |r|²: R(r̂) v = v + s (r_w (r⃗ × v) + r⃗ × (r⃗ × v)) and
    the translation 2 (r̂_w d̂⃗ − d̂_w r̂⃗ + r̂⃗ × d̂⃗) = s (r_w d⃗ − d_w r⃗ + r⃗ × d⃗), so with c = r⃗ × v and
    a = c + d⃗: v' = v + s (r⃗ × a + r_w a − d_w r⃗), n' = n + s (r⃗ × (r⃗ × n) + r_w (r⃗ × n))."""
    rx, ry, rz, rw, dx, dy, dz, dw = b
    s = rx * rx
    s += ry * ry
    s += rz * rz
    s += rw * rw
    np.divide(2.0, s, out=s)
    for vec, out, moves in ((v, pos, True), (n, nrm, False)):
        if vec is None:
            continue
        vx, vy, vz = vec
        c = _cross3(rx, ry, rz, vx, vy, vz)
        if moves:
            for ci, di in zip(c, (dx, dy, dz), strict=True):
                ci += di
        g = _cross3(rx, ry, rz, *c)
        for i, (gi, ci) in enumerate(zip(g, c, strict=True)):
            ci *= rw
            gi += ci
            if moves:
                gi -= dw * (rx, ry, rz)[i]
            gi *= s
            np.add(gi, vec[i], out=out[i])


def skin_dqs_linear(positions, normals, bones, weights, texels, pivots=None):
    """:func:`skin_dqs` as products of per-bone dual quaternions (see the section's head): the same
    signs, the same result within float rounding. Rigs whose vertices share few bones (past
    LINEAR_DENSITY_LIMIT) go to the fast gathers, as the lbs and matrix linear skinners do."""
    dt = texels.dtype
    lead = texels.shape[:-3]
    tx = texels.reshape((-1, *texels.shape[-3:]))
    nb = tx.shape[1]
    if bones.size and (bones.min() < 0 or bones.max() >= nb):
        raise IndexError(f"bone indices must lie in [0, {nb})")
    shape = (*lead, len(positions), 3)
    pos = np.empty((len(tx), len(positions), 3), dt)
    nrm = None if normals is None else np.empty_like(pos)
    if not (len(tx) and len(positions)):
        return pos.reshape(shape), (None if nrm is None else nrm.reshape(shape))
    plan = _DQS_BLOCKS.get(positions, normals, bones, weights, dt)
    if plan.density > LINEAR_DENSITY_LIMIT:
        return skin_dqs_fast(positions, normals, bones, weights, texels, pivots)
    # by component in block order, then interleaved into vertex order once
    dest_pos = np.empty((3, len(tx), len(positions)), dt)
    dest_nrm = None if nrm is None else np.empty_like(dest_pos)
    for f0 in range(0, len(tx), DQS_FRAMES):
        t = tx[f0 : f0 + DQS_FRAMES]
        f = len(t)
        qr, qb = t[:, plan.pair_ref, 0, :], t[:, plan.pair_bone, 0, :]  # (F, P, 4)
        dot = qb[..., 0] * qr[..., 0]  # r_k · r_first as the specification sums it
        for c in range(1, 4):
            dot += qb[..., c] * qr[..., c]
        signed = t[:, plan.pair_bone].reshape(f, -1, 8).transpose(2, 0, 1)  # (8, F, P)
        table = np.where(dot < 0, -signed, signed).reshape(8 * f, -1)
        tile = max(DQS_BLOCK_ROWS, DQS_TILE_ELEMENTS // f)
        i = 0
        while i < len(plan.blocks):
            v0 = plan.blocks[i][0]
            j, m = i, 0
            while j < len(plan.blocks) and (j == i or m + plan.blocks[j][1] <= tile):
                m += plan.blocks[j][1]
                j += 1
            buf = np.empty((8 * f, m), dt)
            for start, cnt, c0, u, x in plan.blocks[i:j]:
                at = slice(start - v0, start - v0 + cnt)
                if u:
                    np.matmul(table[:, c0 : c0 + u], x, out=buf[:, at])
                else:
                    buf[:, at] = 0.0
            vs = slice(v0, v0 + m)
            _dqs_apply(
                buf.reshape(8, f, m),
                plan.positions[:, vs],
                None if nrm is None else plan.normals[:, vs],
                dest_pos[:, f0 : f0 + f, vs],
                None if nrm is None else dest_nrm[:, f0 : f0 + f, vs],
            )
            i = j
    for out, dest in ((pos, dest_pos), (nrm, dest_nrm)):
        for c in range(3 if out is not None else 0):
            out[..., c] = dest[c] if plan.identity else np.take(dest[c], plan.inverse, axis=1)
    return pos.reshape(shape), (None if nrm is None else nrm.reshape(shape))


#: What SKINNERS (evaluate, verify, the bake's accuracy pass) call: the linear skinners (lbs and
#: matrix blend per-bone matrices, dqs per-bone dual quaternions, sign-flipped per first bone).
LINEAR_SKINNERS = {
    "lbs": skin_lbs_linear,
    "matrix": skin_matrix_linear,
    "dqs": skin_dqs_linear,
    "vertex": skin_vertex,
}
SKINNERS.update(LINEAR_SKINNERS)


def skin_matrices_linear(
    positions: np.ndarray,
    bones: np.ndarray,
    weights: np.ndarray,
    mats: np.ndarray,
    normals: np.ndarray | None = None,
    normal_mats: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`skin_matrices` (the reference linear blend skinning) as products: mats (..., B, 4, 4)
    or (..., B, 3, 4) → positions (..., V, 3) in mats' dtype, equal to skin_matrices within float
    rounding (the weighted sums run in another order). With normals and normal_mats (..., B, 3, 3)
    also Σ_k w_k N_k n, (..., V, 3), not normalised."""
    dt = mats.dtype
    lead = mats.shape[:-3]
    m = mats.reshape((-1, *mats.shape[-3:]))
    shape = (*lead, len(positions), 3)
    pos = np.empty((len(m), len(positions), 3), dt)
    nrm = None if normals is None else np.empty_like(pos)
    if bones.size and (bones.min() < 0 or bones.max() >= m.shape[1]):
        raise IndexError(f"bone indices must lie in [0, {m.shape[1]})")
    if len(m) and len(positions):
        blocks = _BLOCKS.get(positions, normals, bones, weights, dt)
        _blend_linear(blocks, [_affine_table(np.moveaxis(m[..., :3, :], (-2, -1), (0, 1)))], 2, [pos])
        if nrm is not None:
            nm = normal_mats.reshape((-1, *normal_mats.shape[-3:])).astype(dt)
            _blend_linear(blocks, [_affine_table(np.moveaxis(nm, (-2, -1), (0, 1)))], 3, [nrm])
    return pos.reshape(shape), (None if nrm is None else nrm.reshape(shape))
