"""Root motion: the root's travel on the ground plane taken out of the bone transforms.

glTF is Y-up, so the ground plane is x, z and the heading is the yaw about +Y. Per sampled frame the
root motion R(t) is a yaw ψ(t) about +Y through the mesh origin followed by a translation
(x(t), 0, z(t)), relative to frame 0 (R(0) is the identity). ``extract`` stores every bone's delta
as R(t)⁻¹ · D(t), so the character stays in place, and the curve in one extra texture slot per
frame (see :mod:`bonevat.decode`, section rootmotion, for how it is read back).

* ψ(t): the twist about +Y of the root bone's delta rotation (swing-twist decomposition,
  ψ = 2 atan2(q_y, q_w)), unwrapped along the frames, minus its value at frame 0;
* (x, z): chosen so that R(t) maps the root pivot's ground position at frame 0, c, onto its
  ground position at t, h(t): (x, z) = h(t) − Ry(ψ(t)) c. In place, the root's pivot then
  stays above c, turned as at frame 0; its height is kept in the bones.

A clip whose root neither moves on the ground nor turns has R ≡ identity: its texels are those of
``keep`` bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonevat.anim.transforms import matrix_to_quat
from bonevat.encode.bones import split_uniform_scale

ROOT_MOTION_MODES = ("auto", "keep", "extract")
#: ``auto`` extracts when some clip travels: its root ends further than this from where it starts,
#: relative to the scene diagonal (a walk cycle strides about half the character's height; a
#: clip whose root ends 1% of it away is in place: the shared assets' in-place cycles end 1 to
#: 2 mm away on a diagonal of about 1.8 m)...
TRAVEL_REL = 1.0e-2
#: ...or ends turned by more than this many radians (2.9°; the in-place walk of tests/assets
#: ends 0.6° turned, its hips swinging ±5.5° on the way).
TRAVEL_YAW = 5.0e-2


@dataclass(frozen=True)
class RootCurve:
    """The root motion of one clip. params : (F, 3) float64 (x, z, ψ) per frame;
    displacement : (3,) the motion over one loop; residual : (F, 3) what the texture stores,
    params − displacement · f / N with N = frames per loop period; closed : whether the in-place
    clip's last pose repeats its first (N = F − 1, else F)."""

    params: np.ndarray
    displacement: np.ndarray
    residual: np.ndarray
    closed: bool


def root_bone(parents: np.ndarray) -> int:
    """The bone whose motion is the root motion: the skeleton's first root joint."""
    roots = np.flatnonzero(np.asarray(parents) < 0)
    return int(roots[0]) if len(roots) else 0


def root_params(root_delta: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    """(F, 4, 4) float64 deltas of the root bone, its pivot (3,) → (F, 3) (x, z, ψ) of R(t)."""
    a = root_delta[:, :3, :3]
    _, r, _ = split_uniform_scale(a)
    q = matrix_to_quat(r)
    yaw = np.unwrap(2.0 * np.arctan2(q[:, 1], q[:, 3]))
    yaw = yaw - yaw[0]
    h = a @ pivot + root_delta[:, :3, 3]
    cx, cz = h[0, 0], h[0, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    x = h[:, 0] - (c * cx + s * cz)
    z = h[:, 2] - (-s * cx + c * cz)
    return np.stack([x, z, yaw], axis=-1)


def root_matrices(params: np.ndarray) -> np.ndarray:
    """(F, 3) (x, z, ψ) → (F, 4, 4) R(t): Ry(ψ) then the translation (x, 0, z)."""
    f = len(params)
    c, s = np.cos(params[:, 2]), np.sin(params[:, 2])
    m = np.zeros((f, 4, 4))
    m[:, 0, 0], m[:, 0, 2], m[:, 2, 0], m[:, 2, 2] = c, s, -s, c
    m[:, 1, 1] = m[:, 3, 3] = 1.0
    m[:, 0, 3], m[:, 2, 3] = params[:, 0], params[:, 1]
    return m


def in_place(deltas: np.ndarray, params: np.ndarray) -> np.ndarray:
    """R(t)⁻¹ · D(t) for deltas (F, B, 4, 4); the identity R leaves them untouched, bit for bit."""
    if not np.any(params):
        return deltas
    m = root_matrices(params)
    inv = np.zeros_like(m)
    inv[:, :3, :3] = np.swapaxes(m[:, :3, :3], 1, 2)
    inv[:, :3, 3] = -np.einsum("fij,fj->fi", inv[:, :3, :3], m[:, :3, 3])
    inv[:, 3, 3] = 1.0
    return inv[:, None] @ deltas


def root_curve(params: np.ndarray, closed: bool) -> RootCurve:
    """The curve of a clip of F frames: Δ is R at the end of a loop, R(last) for a closed clip (its
    last pose repeats the first), else R(last) carried one frame further at the last interval's
    rate (the loop's extra interval blends the last frame into the first)."""
    f = len(params)
    if f < 2:
        return RootCurve(params, np.zeros(3), params.copy(), False)
    disp = params[-1] if closed else 2.0 * params[-1] - params[-2]
    n = f - 1 if closed else f
    residual = params - disp * (np.arange(f)[:, None] / n)
    return RootCurve(params, disp, residual, closed)


def travels(params: np.ndarray, scene_diag: float) -> bool:
    """Whether a clip's root motion (F, 3) counts as travel for ``auto``: its last frame's."""
    end = params[-1]
    return bool(np.hypot(end[0], end[1]) > TRAVEL_REL * scene_diag or abs(end[2]) > TRAVEL_YAW)


def slot_texels(residual: np.ndarray, texels_per_bone: int) -> np.ndarray:
    """(F, 1, T, 4) texels of the root slot: texel 0 = (e_x, e_z, e_ψ, 0); the others (0, 0, 0, 1),
    so that a decoder normalising every slot's quaternion (lbs texel 1) stays finite."""
    out = np.zeros((len(residual), 1, texels_per_bone, 4))
    out[:, 0, 0, :3] = residual
    out[:, 0, 1:, 3] = 1.0
    return out


def residual_drift(residual: np.ndarray, stored: np.ndarray, radius: float) -> float:
    """How far the stored residual's rounding moves a vertex within ``radius`` of the root axis:
    the translation's error plus the yaw's error times the radius (scene units)."""
    d = np.abs(stored.astype(np.float64) - residual)
    return float(np.max(np.hypot(d[:, 0], d[:, 1]) + d[:, 2] * radius, initial=0.0))
