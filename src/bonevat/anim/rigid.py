"""Poses of rigs whose joints carry no shear, composed as (rotation, translation, scale) triples.

When every node that a skeleton's pose needs has a uniform, positive scale (at rest and in the
clip) and every inverse bind matrix is affine with a positive determinant, each world transform is
exactly ``s · R`` plus a translation, and so is each delta D = G · IBM up to the inverse bind's own
departure from ``σ · P`` (its polar factor P and mean singular value σ). Such a pose is composed
here down the hierarchy as quaternions, translations and scales:

    q_w = q_parent ⊗ q_local,   t_w = t_parent + s_parent · R(q_parent) t_local,   s_w = s_parent · s_local

and the delta's rotation is ``q_w ⊗ q(P)``, its mean singular value ``s_w · σ``: in exact arithmetic
the polar factor and scale that the encoders take from D's matrix (polar(s R M) = R · polar(M)), so
``lbs`` and ``dqs`` texels need no polar decomposition and no matrix → quaternion conversion. The
matrices are still produced for every other user of the deltas (by the compiled composition only
when asked, else at their first use: :class:`RigidPose`); both agree with the matrix path
(:func:`bonevat.anim.pose.local_levels` / :func:`~bonevat.anim.pose.world_levels`) to float64
rounding. Rigs outside these conditions take the matrix path.

Arrays are component-major throughout: (C, n, T), C the components, n the nodes of a level of the
hierarchy, T the frames (T = 1 for what a clip does not move).
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass

import numpy as np

from bonevat.anim.curves import _evaluate_group, _segments, channel_groups
from bonevat.anim.transforms import compose_trs, matrix_to_quat
from bonevat.jit import use_kernels
from bonevat.model import Clip, Scene

#: A node's rest matrix counts as its TRS composed when they agree to this many ulps of
#: max(1, |element|): what composing the same TRS twice in another order can differ by.
TRS_MATCH_ULPS = 8
#: An inverse bind's linear part M counts as σ · P (its departure E = M − σ P dropped) when E's
#: largest element is at most this many ulps of σ: below the rounding of the product G · IBM.
IBM_EXACT_ULPS = 4
EPS = float(np.finfo(np.float64).eps)


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a ⊗ b of component-major xyzw quaternions (4, ...) (R(a ⊗ b) = R(a) R(b))."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    out = np.empty((4, *np.broadcast_shapes(a.shape[1:], b.shape[1:])))
    out[0] = aw * bx + ax * bw + ay * bz - az * by
    out[1] = aw * by - ax * bz + ay * bw + az * bx
    out[2] = aw * bz + ax * by - ay * bx + az * bw
    out[3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def qmatrix(q: np.ndarray, out: np.ndarray | None = None, scale: np.ndarray | None = None) -> np.ndarray:
    """Rotation matrices (3, 3, ...) of unit quaternions q (4, ...), times ``scale`` (...) if given,
    rounded as :func:`~bonevat.anim.pose.compose_components` rounds them."""
    x, y, z, w = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.empty((3, 3, *q.shape[1:])) if out is None else out
    m[0, 0] = 1.0 - 2.0 * (yy + zz)
    m[1, 1] = 1.0 - 2.0 * (xx + zz)
    m[2, 2] = 1.0 - 2.0 * (xx + yy)
    m[0, 1] = 2.0 * (xy - wz)
    m[0, 2] = 2.0 * (xz + wy)
    m[1, 0] = 2.0 * (xy + wz)
    m[1, 2] = 2.0 * (yz - wx)
    m[2, 0] = 2.0 * (xz - wy)
    m[2, 1] = 2.0 * (yz + wx)
    if scale is not None:
        m *= scale
    return m


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions along axis 0 (zero stays zero), summed in np.linalg.norm's order."""
    n = np.sqrt(((q[0] * q[0] + q[1] * q[1]) + q[2] * q[2]) + q[3] * q[3])
    return q / np.where(n > 0.0, n, 1.0)


class RigidPose:
    """The rigid parts of the deltas of every bone at T frames, component-major (bones, frames):

    q (4, B, T) unit xyzw, the polar factor of each delta's linear part (any sign); s (B, T) its mean
    singular value; residual (B, T) max abs element of A − s·R relative to s, or None where every
    inverse bind is exactly σ · P (then 0 to rounding); t (3, B, T) the deltas' translations; comp
    (4, 4, B, T) the deltas themselves.

    A pose composed without its matrices (``comp`` None, residual None: each linear part is then
    R(q) · s exactly) forms them at the first use of :attr:`comp`, rounded as
    :func:`rigid_pose_levels` rounds them."""

    __slots__ = ("__weakref__", "_comp", "parts", "q", "residual", "s", "t")

    def __init__(self, q, s, residual, comp, t=None, parts=None):
        if comp is None and (t is None or residual is not None):
            raise ValueError("a pose without matrices needs its translations and no residual")
        self.q, self.s, self.residual, self._comp = q, s, residual, comp
        self.t = comp[:3, 3] if t is None else t
        #: (F, B, 8) frame-major storage that t, s and q are views of (translation, scale,
        #: rotation: bonevat.kernels.pose), or None
        self.parts = parts

    @property
    def comp(self) -> np.ndarray:
        if self._comp is None:
            bones, frames = self.q.shape[1:]
            comp = np.empty((4, 4, bones, frames))
            twice, prod = np.empty((3, bones, frames)), np.empty((4, 3, bones, frames))
            _qmatrix_into(self.q, comp[:3, :3], twice, prod)
            if not _is_one(self.s):
                comp[:3, :3] *= self.s
            comp[:3, 3] = self.t
            comp[3] = np.array([0.0, 0.0, 0.0, 1.0])[:, None, None]
            self._comp = comp
        return self._comp

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """The deltas' shape (F, B, 4, 4)."""
        bones, frames = self.q.shape[1:]
        return (frames, bones, 4, 4)

    @property
    def matrices(self) -> bool:
        """Whether the deltas' matrices are formed already."""
        return self._comp is not None

    def deltas(self) -> np.ndarray:
        """(F, B, 4, 4) the deltas, a read-only view of :attr:`comp` that carries this pose to the
        encoders (:func:`rigid_parts`)."""
        deltas = self.comp.transpose(3, 2, 0, 1)
        remember(deltas, self)
        return deltas


def _is_one(s: np.ndarray) -> bool:
    """Whether ``s`` is the broadcast 1 of an unscaled pose."""
    return s.ndim == 0 or (s.strides == (0,) * s.ndim and s.ravel()[:1].tolist() == [1.0])


@dataclass(frozen=True)
class RigidPlan:
    """What every clip's rigid pose of one skeleton shares (see :func:`rigid_plan`)."""

    order: np.ndarray  # plan nodes level by level: node indices
    offsets: list[int]  # level d is order[offsets[d]:offsets[d + 1]]
    rest_t: np.ndarray  # (3, N, 1) rest translations in ``order``
    rest_q: np.ndarray  # (4, N, 1) unit rest rotations
    rest_s: np.ndarray | None  # (N, 1) rest uniform scales, None when all are 1
    slot: dict  # node index → position in ``order``
    bones: list  # per level: (skeleton bone indices, positions in the level, whether all in order) or None
    links: list  # per level below the first: how its nodes' parents are found (see _link)
    q_ibm: np.ndarray | None  # (4, B, 1) q(P) of each inverse bind, None when every P is I
    sigma: np.ndarray  # (B, 1) mean singular value of each inverse bind's linear part
    t_ibm: np.ndarray  # (3, B, 1) each inverse bind's translation
    m_ibm: np.ndarray | None  # (3, 3, B, 1) the linear parts where some E is not negligible, else None
    e_ibm: np.ndarray | None  # (3, 3, B, 1) E = M − σ P, with m_ibm
    #: (parent of each node in ``order`` as its position there, −1 for a root; each bone's node's
    #: position): the hierarchy as the compiled composition walks it (bonevat.kernels.pose)
    kernel_links: tuple[np.ndarray, np.ndarray]
    #: rest_t (3, N), rest_q (4, N), rest_s (N,) (ones when None), contiguous, for the kernel
    kernel_rest: tuple[np.ndarray, np.ndarray, np.ndarray]
    #: q_ibm (4, B) (zeros (4, 1) when None), sigma (B,), t_ibm (3, B), contiguous, for the kernel
    kernel_ibm: tuple[np.ndarray, np.ndarray, np.ndarray]


def _runs(index: np.ndarray):
    """``index`` as a slice where it is a run of consecutive integers (a plain slice copies faster)."""
    if len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        return slice(int(index[0]), int(index[0]) + len(index))
    return index


def _link(parents: np.ndarray, above: int):
    """How a level's nodes find their parents among the ``above`` nodes of the level above: None
    when node i's parent is node i, m when each parent has m children in a row (in order), else
    the parents' positions to gather."""
    if above == 0:
        return None
    if len(parents) % above == 0:
        m = len(parents) // above
        if np.array_equal(parents, np.repeat(np.arange(above), m)):
            return None if m == 1 else m
    return parents


def _split(x: np.ndarray, m: int) -> np.ndarray:
    """A view of x (..., n, T) as (..., n / m, m, T), never a copy (the caller writes through it)."""
    if x.shape[-2] == 1 and m > 1:  # a rest value shared by all: broadcast
        return x[..., None, :]
    v = x.view()
    v.shape = (*x.shape[:-2], x.shape[-2] // m, m, x.shape[-1])
    return v


def rigid_plan(scene: Scene, plan, bone_nodes, inverse_binds: np.ndarray) -> RigidPlan | None:
    """The :class:`RigidPlan` of a :class:`~bonevat.anim.pose.PosePlan` made for a skeleton's
    ``bone_nodes`` (B,) and its inverse binds (B, 4, 4), or None when the rig needs the matrix
    path: a node of non-uniform, zero or negative rest scale, a rest matrix that is not its TRS
    composed, an inverse bind that is not affine or not of positive determinant. Kept in the plan's cache."""
    key = "rigid"
    hit = plan.cache.get(key)
    if hit is not None and hit[0]() is inverse_binds:
        return hit[1]
    result = _make_rigid_plan(scene, plan, bone_nodes, inverse_binds)
    plan.cache[key] = (weakref.ref(inverse_binds), result)
    return result


def _make_rigid_plan(scene: Scene, plan, bone_nodes, ibm: np.ndarray) -> RigidPlan | None:
    order = [i for level in plan.levels for i in level]
    if not order:
        return None
    nodes = [scene.nodes[i] for i in order]
    t = np.array([n.translation for n in nodes], dtype=np.float64)
    r = np.array([n.rotation for n in nodes], dtype=np.float64)
    s = np.array([n.scale for n in nodes], dtype=np.float64)
    if not (np.all(s[:, 0] > 0.0) and np.all(s == s[:, :1])) or np.any(np.all(r == 0.0, axis=1)):
        return None
    mats = np.array([n.matrix for n in nodes], dtype=np.float64)
    composed = compose_trs(t, r, s)
    if np.any(mats[:, 3] != (0.0, 0.0, 0.0, 1.0)) or np.any(
        np.abs(mats - composed) > TRS_MATCH_ULPS * EPS * np.maximum(1.0, np.abs(mats))
    ):
        return None
    if len(ibm) == 0 or np.any(ibm[:, 3] != (0.0, 0.0, 0.0, 1.0)):
        return None
    m = ibm[:, :3, :3]
    if np.any(np.linalg.det(m) <= 0.0):
        return None
    u, sv, vt = np.linalg.svd(m)
    p = u @ vt
    if np.any(np.linalg.det(p) <= 0.0):
        return None
    sigma = sv.mean(axis=-1)
    e = m - sigma[:, None, None] * p
    exact = np.abs(e).max(axis=(1, 2)) <= IBM_EXACT_ULPS * EPS * sigma
    q_p = matrix_to_quat(p)
    identity = np.all(q_p == (0.0, 0.0, 0.0, 1.0))
    offsets = np.cumsum([0, *(len(level) for level in plan.levels)]).tolist()
    slot = {int(n): k for k, n in enumerate(order)}
    at = [slot[int(n)] for n in bone_nodes]
    bones = []
    for d in range(len(plan.levels)):
        members = [b for b, k in enumerate(at) if offsets[d] <= k < offsets[d + 1]]
        positions = np.array([at[b] - offsets[d] for b in members], dtype=np.int64)
        if members:
            whole = len(members) == offsets[d + 1] - offsets[d] and np.array_equal(
                positions, np.arange(len(positions))
            )
            bones.append((_runs(np.array(members, dtype=np.int64)), _runs(positions), whole))
        else:
            bones.append(None)
    unit = np.all(s[:, 0] == 1.0)
    rest_q = normalize(r.T)
    parent_slots = np.concatenate(
        [np.full(len(plan.levels[0]), -1, np.int64)]
        + [offsets[d - 1] + np.asarray(plan.parents[d], np.int64) for d in range(1, len(plan.levels))]
    )
    return RigidPlan(
        order=np.array(order, dtype=np.int64),
        offsets=offsets,
        rest_t=t.T[:, :, None].copy(),
        rest_q=rest_q[:, :, None].copy(),
        rest_s=None if unit else s[:, :1].copy(),
        slot=slot,
        bones=bones,
        links=[
            _link(np.asarray(p, dtype=np.intp), len(above))
            for p, above in zip(plan.parents, [[], *plan.levels[:-1]], strict=True)
        ],
        q_ibm=None if identity else q_p.T[:, :, None].copy(),
        sigma=sigma[:, None],
        t_ibm=ibm[:, :3, 3].T[:, :, None].copy(),
        m_ibm=None if exact.all() else np.moveaxis(m, 0, -1)[..., None].copy(),
        e_ibm=None if exact.all() else np.moveaxis(e, 0, -1)[..., None].copy(),
        kernel_links=(parent_slots, np.array(at, dtype=np.int64)),
        kernel_rest=(np.ascontiguousarray(t.T), np.ascontiguousarray(rest_q), np.ascontiguousarray(s[:, 0])),
        kernel_ibm=(
            np.zeros((4, 1)) if identity else np.ascontiguousarray(q_p.T),
            np.ascontiguousarray(sigma),
            np.ascontiguousarray(ibm[:, :3, 3].T),
        ),
    )


class NotRigid(Exception):
    """Raised by :func:`rigid_pose` for a pose the matrix path must take after all."""


def clip_channels(clip: Clip | None, slot: dict) -> tuple[list, list]:
    """(the channels of ``clip`` on the plan's nodes, their :func:`~bonevat.anim.curves.channel_groups`)."""
    channels = [] if clip is None else [c for c in clip.channels if c.node in slot]
    return channels, channel_groups(channels)


def clip_groups(plan, clip: Clip | None, slot: dict) -> tuple[list, list]:
    """:func:`clip_channels`, found once per clip and kept with the plan (the rate search samples a
    clip several times; a clip is not changed once read, and one whose channels were replaced since
    is grouped again)."""
    if clip is None:
        return [], []
    key, ids = ("rigid-groups", id(clip)), tuple(map(id, clip.channels))
    hit = plan.cache.get(key)
    if hit is not None and hit[0] is clip and hit[1] == ids:
        return hit[2]
    found = clip_channels(clip, slot)
    plan.cache[key] = (clip, ids, found)
    return found


def clip_is_rigid(clip: Clip | None, slot: dict, found: tuple | None = None) -> bool:
    """Whether ``clip`` keeps the plan's nodes rigid: every scale channel uniform and positive (LINEAR
    and STEP keys that are: what lies between keys is then too), and no rotation key of zero length
    (which the matrix path poses as no rotation, and no quaternion product can). The keys are
    tested a group of channels at a time (:func:`clip_channels`, or ``found``, what it gave), each
    group's keys stacked (one numpy pass per group, not one per channel)."""
    if clip is None:
        return True
    channels, groups = clip_channels(clip, slot) if found is None else found
    for members, values in groups:
        first = channels[members[0]]
        if first.path == "rotation":  # (C, K, 4), cubic (C, K, 3, 4): tangents too
            zero = values == 0.0
            if zero.any() and zero.all(axis=-1).any():  # the reduction along 4 only where it can be true
                return False
        elif first.path == "scale":
            if first.interpolation == "CUBICSPLINE":
                return False
            if not (np.all(values[..., 0] > 0.0) and np.all(values == values[..., :1])):
                return False
    return True


def _locals(clip: Clip | None, times: np.ndarray, rp: RigidPlan):
    """Local (translation (3, N, T|1), rotation (4, N, T|1), scale (N, T|1) or None) of the plan's
    nodes in ``rp.order``, the unanimated components at rest."""
    t, q, s = rp.rest_t, rp.rest_q, rp.rest_s
    channels = [] if clip is None else [c for c in clip.channels if c.node in rp.slot]
    if not channels:
        return t, q, s
    count, n = len(times), len(rp.order)
    full = {}
    for members, values in channel_groups(channels):
        first = channels[members[0]]
        path = first.path
        if path not in full:
            rest = {"translation": t, "rotation": q, "scale": s}[path]
            if path == "scale":
                arr = np.empty((n, count))
                arr[...] = 1.0 if rest is None else rest
            else:
                arr = np.empty((len(rest), n, count))
                animated = len({rp.slot[c.node] for c in channels if c.path == path})
                if animated < n:  # every node's component is overwritten below otherwise
                    arr[...] = rest
            full[path] = arr
        slots = _runs(np.array([rp.slot[channels[c].node] for c in members]))
        if path == "rotation" and first.interpolation == "LINEAR" and len(first.times) > 1:
            if isinstance(slots, slice):
                _slerp_into(full[path][:, slots], values, first.times, times)
            else:  # a fancy index would write into a copy
                out = np.empty((4, len(members), count))
                _slerp_into(out, values, first.times, times)
                full[path][:, slots] = out
            continue
        _evaluate_into(full[path], slots, first, values, times)
    t = full.get("translation", t)
    q = full.get("rotation", q)
    if "scale" in full:
        s = None if np.all(full["scale"] == 1.0) else full["scale"]
    return t, q, s


def _evaluate_into(full: np.ndarray, slots, first, values: np.ndarray, times: np.ndarray) -> None:
    """full[slots] (component-major (C, N, T), or (N, T) for scale) = the group of channels like
    ``first`` with ``values`` at ``times`` by :func:`~bonevat.anim.curves._evaluate_group`,
    rotations normalised; NotRigid where a cubic rotation passes through zero length."""
    path = first.path
    values = _evaluate_group(first.interpolation, path == "rotation", first.times, values, times)
    if path == "rotation" and np.any(np.all(values == 0.0, axis=1)):
        raise NotRigid("a cubic rotation passes through zero length")
    if path == "rotation":
        if first.interpolation == "STEP" or len(first.times) == 1:
            values = normalize(np.moveaxis(values, 1, 0))  # slerp and cubic come normalised
            full[:, slots] = values
        else:
            full[:, slots] = np.moveaxis(values, 1, 0)
    elif path == "scale":
        full[slots] = values[:, 0]
    else:
        full[:, slots] = np.moveaxis(values, 1, 0)


def kernel_locals(clip: Clip | None, times: np.ndarray, rp: RigidPlan, found: tuple | None = None) -> dict:
    """A clip's locals as the compiled pose (:func:`bonevat.kernels.pose.compose_clip`) reads them:
    LINEAR rotation and translation channels as their keys and each frame's key interval, to be
    interpolated in the kernel; every other channel evaluated here as :func:`_locals` evaluates it;
    each node told where its components come from (its rest, the evaluated arrays, or a LINEAR
    channel). found : the clip's :func:`clip_channels`, if known."""
    n, count = len(rp.order), len(times)
    t_src, q_src, s_src = (np.full(n, -1, np.int64) for _ in range(3))
    full: dict[str, np.ndarray] = {}
    lerps, slerps, seg_k, seg_u = [], [], [], []
    segment_of: dict[int, int] = {}  # id of a key-times array → its group's row of seg_k, seg_u
    channels, groups = clip_channels(clip, rp.slot) if found is None else found
    for members, values in groups:
        first = channels[members[0]]
        path = first.path
        where = np.array([rp.slot[channels[c].node] for c in members], dtype=np.int64)
        if first.interpolation == "LINEAR" and len(first.times) > 1 and path != "scale":
            g = segment_of.get(id(first.times))
            if g is None:  # groups keyed at the same times (one array: channel_groups) share their segments
                k, u, _ = _segments(first.times, times)
                g = segment_of[id(first.times)] = len(seg_k)
                seg_k.append(k)
                seg_u.append(u)
            if path == "rotation":
                at = sum(len(v) for v, _ in slerps)
                q_src[where] = at + np.arange(len(members))
                slerps.append((values, g))
            else:
                at = sum(len(v) for v, _ in lerps)
                t_src[where] = at + np.arange(len(members))
                lerps.append((values, g))
            continue
        if path not in full:
            full[path] = (
                np.empty((n, count))
                if path == "scale"
                else np.empty((3 if path == "translation" else 4, n, count))
            )
        _evaluate_into(full[path], where, first, values, times)
        {"translation": t_src, "rotation": q_src, "scale": s_src}[path][where] = -2
    has_scale = rp.rest_s is not None
    if "scale" in full:
        animated = s_src == -2
        has_scale = has_scale or not np.all(full["scale"][animated] == 1.0)
    return {
        "t_src": t_src,
        "q_src": q_src,
        "s_src": s_src,
        "lt": full.get("translation", np.empty((3, 1, 1))),
        "lq": full.get("rotation", np.empty((4, 1, 1))),
        "ls": full.get("scale", np.empty((1, 1))),
        "has_scale": has_scale,
        "lerp_v": _stack_keys([v for v, _ in lerps], 3),
        "lerp_grp": _group_of(lerps),
        "slerp_keys": _stack_keys([v for v, _ in slerps], 4),
        "slerp_grp": _group_of(slerps),
        "seg_k": np.array(seg_k, dtype=np.int64).reshape(len(seg_k), count),
        "seg_u": np.array(seg_u, dtype=np.float64).reshape(len(seg_u), count),
    }


def _group_of(items: list) -> np.ndarray:
    """(C,) the segment group of each channel of ``items`` [(values (C_i, K, W), group)]."""
    if not items:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([np.full(len(v), g, np.int64) for v, g in items])


def _stack_keys(values: list[np.ndarray], width: int) -> np.ndarray:
    """Groups' keys (C_i, K_i, W) stacked into (C, max K, W) (shorter groups padded)."""
    if not values:
        return np.empty((0, 2, width))
    if len(values) == 1:
        return np.ascontiguousarray(values[0], dtype=np.float64)
    out = np.zeros((sum(len(v) for v in values), max(v.shape[1] for v in values), width))
    at = 0
    for v in values:
        out[at : at + len(v), : v.shape[1]] = v
        at += len(v)
    return out


def _slerp_into(out: np.ndarray, values: np.ndarray, times: np.ndarray, t: np.ndarray) -> None:
    """out (4, C, T) = the LINEAR rotation channels ``values`` (C, K, 4) keyed at ``times`` at t (T,):
    :func:`~bonevat.anim.curves.evaluate`'s slerp to float64 rounding, the arc of each key
    interval taken once and the frames written in place."""
    chans, count = values.shape[0], len(t)
    k, u, _ = _segments(times, t)
    v = np.moveaxis(values, -1, 0)  # (4, C, K)
    q0, q1 = v[:, :, :-1], v[:, :, 1:]
    d = ((q0[0] * q1[0] + q0[1] * q1[1]) + q0[2] * q1[2]) + q0[3] * q1[3]  # (C, K-1)
    q1 = np.where(d < 0.0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(d), -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9
    inv = 1.0 / np.where(near, 1.0, sin_theta)
    # per interval: q0 (4), q1 on q0's side (4), the arc and 1 / its sine, expanded to the frames
    # in one step (a repeat where the frames run in order, which copies fastest)
    per = np.empty((10, chans, len(times) - 1))
    per[:4], per[4:8], per[8], per[9] = q0, q1, theta, inv
    if count > 1 and np.all(k[1:] >= k[:-1]):
        at = np.repeat(per, np.bincount(k, minlength=per.shape[2]), axis=2)
    else:
        at = np.take(per, k, axis=2)
    a, b = _SCRATCH.arrays((chans, count), 2, "slerp")
    np.multiply(at[8], 1.0 - u, out=a)
    np.sin(a, out=a)
    a *= at[9]
    np.multiply(at[8], u, out=b)
    np.sin(b, out=b)
    b *= at[9]
    if near.any():
        near_k = np.take(near, k, axis=1)
        np.copyto(a, np.broadcast_to(1.0 - u, a.shape), where=near_k)
        np.copyto(b, np.broadcast_to(u, b.shape), where=near_k)
    np.multiply(at[:4], a, out=out)
    at[4:8] *= b
    out += at[4:8]
    squares, g = at[:4], at[8]  # free now
    np.multiply(out, out, out=squares)
    np.add(squares[0], squares[1], out=g)  # np.linalg.norm's order
    g += squares[2]
    g += squares[3]
    np.sqrt(g, out=g)
    g[g == 0.0] = 1.0
    np.divide(1.0, g, out=g)
    out *= g


#: Scratch arrays larger than this (all of one request together) are not kept between calls.
SCRATCH_KEEP_BYTES = 32 * 2**20


class _Scratch(threading.local):
    """Reused float64 buffers, one set per thread: numpy's fresh arrays of more than 128 KiB come
    from the system page by page, which costs more than the arithmetic on them."""

    def __init__(self):
        self.pool: dict[tuple, list[np.ndarray]] = {}

    def arrays(self, shape: tuple, count: int, tag: str) -> list[np.ndarray]:
        key = (tag, shape)
        have = self.pool.get(key)
        if have is None or len(have) < count:
            have = [np.empty(shape) for _ in range(count)]
            if count * have[0].nbytes > SCRATCH_KEEP_BYTES:
                return have  # too large to keep between calls
            if len(self.pool) > 64:
                self.pool.clear()
            self.pool[key] = have
        return have


_SCRATCH = _Scratch()


def scratch(shape: tuple, count: int, tag: str) -> list[np.ndarray]:
    """``count`` reused float64 arrays of ``shape`` under ``tag`` (this thread's; their contents are
    whatever the last user left, and the next call with the same tag and shape hands them out again)."""
    return _SCRATCH.arrays(shape, count, tag)


def _qmul_into(a: np.ndarray, b: np.ndarray, out: np.ndarray, prod: np.ndarray) -> np.ndarray:
    """out (4, ...) = a ⊗ b (see :func:`qmul`); prod a (4, 4, ...) scratch array for the products."""
    np.multiply(a[:, None], b[None, :], out=prod)  # prod[i, j] = a_i b_j
    for o, (first, *rest) in zip(
        out,
        (
            ((3, 0), (0, 3, 1), (1, 2, 1), (2, 1, -1)),
            ((3, 1), (0, 2, -1), (1, 3, 1), (2, 0, 1)),
            ((3, 2), (0, 1, 1), (1, 0, -1), (2, 3, 1)),
            ((3, 3), (0, 0, -1), (1, 1, -1), (2, 2, -1)),
        ),
        strict=True,
    ):
        i, j, sign = rest[0]
        (np.add if sign > 0 else np.subtract)(prod[first], prod[i, j], out=o)
        for i, j, sign in rest[1:]:
            (np.add if sign > 0 else np.subtract)(o, prod[i, j], out=o)
    return out


def _qmatrix_into(q: np.ndarray, out: np.ndarray, twice: np.ndarray, prod: np.ndarray) -> np.ndarray:
    """out (3, 3, ...) = R(q) of unit quaternions q (4, ...); twice (3, ...) and prod (4, 3, ...)
    scratch arrays."""
    np.add(q[:3], q[:3], out=twice)
    np.multiply(q[:, None], twice[None], out=prod)  # prod[i, j] = 2 q_i q_j
    for i, (a, b) in enumerate(((1, 2), (0, 2), (0, 1))):  # 1 − 2 (a² + b²)
        np.add(prod[a, a], prod[b, b], out=out[i, i])
        np.subtract(1.0, out[i, i], out=out[i, i])
    for (i, j), (a, b, op) in (
        ((0, 1), ((0, 1), (3, 2), np.subtract)),
        ((0, 2), ((0, 2), (3, 1), np.add)),
        ((1, 0), ((0, 1), (3, 2), np.add)),
        ((1, 2), ((1, 2), (3, 0), np.subtract)),
        ((2, 0), ((0, 2), (3, 1), np.subtract)),
        ((2, 1), ((1, 2), (3, 0), np.add)),
    ):
        op(prod[a], prod[b], out=out[i, j])
    return out


def _matvec_into(m: np.ndarray, v: np.ndarray, out: np.ndarray, prod: np.ndarray) -> np.ndarray:
    """out (3, ...) = m v for matrices m (3, 3, ...) and vectors v (3, ...); prod a (3, 3, ...)
    scratch array."""
    np.multiply(m, v[None], out=prod)
    np.add(prod[:, 0], prod[:, 1], out=out)
    out += prod[:, 2]
    return out


def rigid_pose(
    scene: Scene,
    clip: Clip | None,
    times: np.ndarray,
    plan,
    rp: RigidPlan,
    bones: int,
    matrices: bool = True,
) -> RigidPose:
    """The deltas of the skeleton's ``bones`` bones at ``times`` composed as rigid transforms: by the
    compiled composition (:mod:`bonevat.kernels.pose`, equal bit for bit) where the inverse binds
    are σ · P exactly and the kernels are wanted (:func:`bonevat.jit.use_kernels`), else level by
    level (:func:`rigid_pose_levels`). matrices : False lets the compiled composition leave the
    matrices out (formed at their first use, :attr:`RigidPose.comp`)."""
    if rp.m_ibm is not None or not use_kernels(bones * len(times)):
        return rigid_pose_levels(scene, clip, times, plan, rp, bones)
    from bonevat.kernels.pose import compose_clip

    inputs = kernel_locals(clip, times, rp, clip_groups(plan, clip, rp.slot))
    comp, t, q, s, parts = compose_clip(rp, inputs, bones, len(times), matrices)
    return RigidPose(q, s, None, comp, t, parts)


def rigid_pose_levels(
    scene: Scene, clip: Clip | None, times: np.ndarray, plan, rp: RigidPlan, bones: int
) -> RigidPose:
    """:func:`rigid_pose` in numpy, a level of the hierarchy at a time (its specification)."""
    count = len(times)
    lt, lq, ls = _locals(clip, times, rp)
    comp = np.empty((4, 4, bones, count))
    comp[3] = np.array([0.0, 0.0, 0.0, 1.0])[:, None, None]
    q_out = np.empty((4, bones, count))
    scaled = ls is not None or rp.rest_s is not None or np.any(rp.sigma != 1.0)
    s_out = np.empty((bones, count)) if scaled else np.broadcast_to(1.0, (bones, count))
    residual = None if rp.m_ibm is None else np.empty((bones, count))
    prev = None
    for d in range(len(plan.levels)):
        a, b = rp.offsets[d], rp.offsets[d + 1]
        n = b - a
        t_l, q_l = lt[:, a:b], lq[:, a:b]
        s_l = None if ls is None else ls[a:b]
        frames = max(t_l.shape[-1], q_l.shape[-1], 1 if s_l is None else s_l.shape[-1])
        if prev is not None:
            frames = max(frames, prev[0].shape[-1])
        shape = (n, frames)
        store = _SCRATCH.arrays((17, *shape), 2, "level")[d % 2]  # ping-pong with the level above
        work = _SCRATCH.arrays((19, *shape), 1, "work")[0]
        prod, twice = work[:16].reshape(4, 4, *shape), work[16:19]
        q, r, t, s = store[0:4], store[4:13].reshape(3, 3, *shape), store[13:16], None
        bones_here = rp.bones[d]
        # whether q and r are already the outputs of this level's bones (then nothing is copied)
        q_in_place = r_in_place = False
        if bones_here is not None and bones_here[2] and frames == count and isinstance(bones_here[0], slice):
            # the level is these bones in order: its rotations are their deltas' (an inverse bind
            # without rotation or scale), composed straight into the outputs
            if rp.q_ibm is None:
                q, q_in_place = q_out[:, bones_here[0]], True
                if not scaled and rp.m_ibm is None:
                    r, r_in_place = comp[:3, :3, bones_here[0]], True
        if prev is None:
            q[...] = q_l
            t[...] = t_l
            if s_l is not None:
                s = store[16]
                s[...] = s_l
        else:
            pq, pr, pt, ps = prev
            link = rp.links[d]
            if link is None:  # each node below the one at its position in the level above
                gq, gr, gt, gs = pq, pr, pt, ps
                vq, vt, vprod, lq_, lt_, ls_ = q, t, prod, q_l, t_l, s_l
            elif isinstance(link, int):  # each node of the level above has ``link`` in a row
                gq, gr, gt = pq[..., None, :], pr[..., None, :], pt[..., None, :]
                gs = None if ps is None else ps[..., None, :]
                vq, vt, vprod = _split(q, link), _split(t, link), _split(prod, link)
                lq_, lt_ = _split(q_l, link), _split(t_l, link)
                ls_ = None if s_l is None else _split(s_l, link)
            else:
                gather = _SCRATCH.arrays((16, *shape), 1, "gather")[0]
                gq, gr, gt = gather[0:4], gather[4:13].reshape(3, 3, *shape), gather[13:16]
                for src, dst in ((pq, gq), (pr, gr), (pt, gt)):
                    if src.shape[-1] != frames:
                        src = np.broadcast_to(src, (*src.shape[:-1], frames))
                    np.take(src, link, axis=-2, out=dst, mode="clip")
                gs = None if ps is None else np.take(np.broadcast_to(ps, (len(ps), frames)), link, axis=0)
                vq, vt, vprod, lq_, lt_, ls_ = q, t, prod, q_l, t_l, s_l
            _qmul_into(gq, lq_, vq, vprod)
            _matvec_into(gr, lt_, vt, vprod[:3, :3])
            if gs is not None or ls_ is not None:
                s = store[16]
                vs = s if link is None or not isinstance(link, int) else _split(s, link)
                if gs is None:
                    vs[...] = ls_
                else:
                    vs[...] = gs
                    vt *= vs
                    if ls_ is not None:
                        vs *= ls_
            vt += gt
        _qmatrix_into(q, r, twice, prod[:, :3])
        prev = (q, r, t, s)
        if bones_here is None:
            continue
        idx, pos, whole = bones_here
        bq, br, bt = (q, r, t) if whole else (q[:, pos], r[:, :, pos], t[:, pos])
        bs = None if s is None else (s if whole else s[pos])
        sigma, t_ibm = rp.sigma[idx], rp.t_ibm[:, idx]
        k = bq.shape[1]
        moved = _matvec_into(br, t_ibm, twice[:, :k], prod[:3, :3, :k])
        if bs is not None:
            moved *= bs
        moved += bt
        if rp.q_ibm is None:
            dq, dr = bq, br
        else:
            dq = qmul(bq, rp.q_ibm[:, idx])
            dr = qmatrix(dq)
        ds = sigma if bs is None else bs * sigma
        if rp.m_ibm is None:
            lin = dr if not scaled else dr * ds
        else:
            m, e = rp.m_ibm[:, :, idx], rp.e_ibm[:, :, idx]
            lin = np.einsum("ikn...,kjn...->ijn...", br, m)
            if bs is not None:
                lin *= bs
            re = np.abs(np.einsum("ikn...,kjn...->ijn...", br, e))
            residual[idx] = re.reshape(9, *re.shape[2:]).max(axis=0) / sigma
        comp[:3, 3, idx] = moved
        if not (r_in_place and lin is r):
            comp[:3, :3, idx] = lin
        if not (q_in_place and dq is q):
            q_out[:, idx] = dq
        if scaled:
            s_out[idx] = ds
    return RigidPose(q_out, s_out, residual, comp)


#: The rigid parts of recent deltas, by id(deltas): (a weak reference to the deltas, RigidPose)
_POSES: dict[int, tuple] = {}


def remember(deltas: np.ndarray, pose: RigidPose) -> None:
    """Keep ``pose`` as the rigid parts of ``deltas`` (read-only from here on) while it lives."""
    deltas.flags.writeable = False
    key = id(deltas)

    def forget(ref, key=key):
        if _POSES.get(key, (None,))[0] is ref:
            del _POSES[key]

    _POSES[key] = (weakref.ref(deltas, forget), pose)


def rigid_parts(deltas) -> RigidPose | None:
    """The :class:`RigidPose` that ``deltas`` (the very array :func:`remember` was given) came with,
    ``deltas`` itself where it is a RigidPose (:func:`bonevat.sample.sample_pose`), or None."""
    if isinstance(deltas, RigidPose):
        return deltas
    hit = _POSES.get(id(deltas))
    return hit[1] if hit is not None and hit[0]() is deltas else None
