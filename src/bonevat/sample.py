"""Sampling clips into per-frame delta transforms D_j(t) = G_j(t) · IBM_j.

Frames are spaced evenly from a clip's first keyframe to its last: ``frames = round(span · fps) +
1``, so the first frame is the first pose and the last frame the last pose. The span is exact
(:func:`bonevat.keyrate.clip_span`: a whole number of key intervals on the keys' rational grid, else
the rational nearest the end times' float32 values), and so is the effective rate ``(frames − 1) /
span``, stored per clip; it differs from the requested fps by less than half a frame over the clip,
and is the requested rate itself when that is a multiple of the key rate. Looping playback wraps
from the last frame to the first, so a clip whose last pose repeats its first loops seamlessly
without an extra wrap row.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from bonevat.anim.pose import (
    affine_product,
    local_levels,
    pose_plan,
    rest_world_matrices,
    to_components,
    world_levels,
)
from bonevat.anim.rigid import NotRigid, RigidPose, clip_groups, clip_is_rigid, rigid_plan, rigid_pose
from bonevat.errors import InputError
from bonevat.keyrate import KEY_GRID_SLACK, clip_span, half_ulp32
from bonevat.model import Clip
from bonevat.rig import Character


@dataclass(frozen=True)
class FrameGrid:
    """Where a clip is sampled. times : (F,) float64 seconds, clip-absolute; exact : frames per
    second, exact (0 for a single pose; of the last section where there are sections); rate : the
    same as the nearest float; sections : None (evenly spaced frames) or ((K, F, m), ...) as
    :class:`bonevat.decode.ClipRows` holds them, key intervals of 1 / key_rate seconds; held : the
    frames i of the grid's STEP jumps (:func:`step_jumps`): frame i holds the pose just before the
    jump, frame i + 1 the pose at it, both on the same key, so that no blend crosses the jump."""

    times: np.ndarray
    exact: Fraction
    sections: tuple | None = None
    key_rate: Fraction | None = None
    held: tuple = ()

    @property
    def rate(self) -> float:
        return float(self.exact)

    @property
    def count(self) -> int:
        return len(self.times)

    @property
    def sectioned(self) -> bool:
        """Frames in more than one section (else evenly spaced)."""
        return self.sections is not None and len(self.sections) > 1

    def frame_at_key(self, keys: np.ndarray) -> np.ndarray:
        """The frame on each key interval boundary ``keys`` (a grid made by :func:`sectioned_grid`)."""
        keys = np.asarray(keys)
        out = np.zeros(keys.shape, dtype=np.int64)
        for k, first, m in self.sections:
            out = np.where(keys >= k, first + (keys - k) * m, out)
        return out

    @property
    def span(self) -> Fraction:
        """Seconds from the first frame to the last, exact."""
        if self.sections is not None:
            k, first, m = self.sections[-1]
            return (k + Fraction(self.count - 1 - first, m)) / self.key_rate
        return (self.count - 1) / self.exact if self.exact else Fraction(0)


#: At most this many sections per clip (constants a shader looks up; bonevat.stages.sections).
MAX_SECTIONS = 8


def step_jumps(clip: Clip, key_rate: Fraction, intervals: int) -> dict[int, tuple[float, float]]:
    """{K: (before, at)} for each key K (0 < K ≤ intervals) of the clip's key grid at which a STEP
    channel changes its value, the key's time within the key grid's own tolerance (a thousandth of a
    key interval and the float32 rounding of the key and the clip's start): ``before`` samples the
    pose just before the jump (below both the grid's time of K and the key's), ``at`` the pose at
    it (the later of the two)."""
    span = float(intervals / key_rate)
    out: dict[int, tuple[float, float]] = {}
    for ch in clip.channels:
        if ch.interpolation != "STEP" or len(ch.times) < 2:
            continue
        changes = np.any(ch.values[1:] != ch.values[:-1], axis=tuple(range(1, ch.values.ndim)))
        for t in np.asarray(ch.times[1:][changes], dtype=np.float64):
            x = (t - clip.start) * intervals / span
            k = round(x)
            slack = KEY_GRID_SLACK + float(half_ulp32(t) + half_ulp32(clip.start)) * intervals / span
            if not 0 < k <= intervals or abs(x - k) > slack:
                continue
            grid_t = clip.start + k * span / intervals if k < intervals else clip.end
            lo, hi = out.get(k, (grid_t, grid_t))
            out[k] = (min(lo, t), max(hi, t))
    return {k: (float(np.nextafter(lo, -np.inf)), hi) for k, (lo, hi) in sorted(out.items())}


def sectioned_grid(
    clip: Clip, key_rate: Fraction, intervals: int, multiples: list[tuple[int, int]], jumps: bool = True
) -> FrameGrid:
    """Frames on the key grid of ``clip`` (``intervals`` key intervals at ``key_rate``), key
    interval K on holding m frame intervals each for every (K, m) of ``multiples`` (K increasing
    from 0). One section is the even grid of ``key_rate · m`` itself.

    jumps : at each STEP jump on the key grid (:func:`step_jumps`) a section starts (the run there
    split where none did), one frame later than the run before ends: that frame holds the pose
    just before the jump, sampled there (``FrameGrid.held``). A jump on the last key gets a section
    of its own past the last interval. Where the sections would then be more than
    :data:`MAX_SECTIONS`, the grid has no jump frames."""
    found = step_jumps(clip, key_rate, intervals) if jumps else {}
    # a section on the last key is a jump's there (a grid's own sections given back)
    runs = [(int(k), int(m)) for k, m in multiples if k < intervals or k == 0]
    if found:
        starts = {k for k, _ in runs}
        for k in found:
            if k < intervals and k not in starts:
                m = [mm for kk, mm in runs if kk < k][-1]
                runs.append((k, m))
        runs.sort()
        if len(runs) + (intervals in found) > MAX_SECTIONS:
            found, runs = {}, [(int(k), int(m)) for k, m in multiples if k < intervals or k == 0]
    sections, first, xs, before, at = [], 0, [], {}, {}
    bounds = [k for k, _ in runs[1:]] + [intervals]
    for (k, m), end in zip(runs, bounds, strict=True):
        if k in found:
            xs.append([k])
            before[first], at[first + 1] = found[k]
            first += 1
        sections.append((k, first, m))
        xs.append(k + np.arange((end - k) * m) / m)
        first += (end - k) * m
    if intervals in found:
        xs.append([intervals])
        before[first], at[first + 1] = found[intervals]
        first += 1
        sections.append((intervals, first, runs[-1][1]))
    x = np.concatenate([*xs, [intervals]])
    span = intervals / key_rate
    times = np.minimum(clip.start + x * float(span) / intervals, clip.end)
    times[-1] = clip.end
    for i, t in (before | at).items():
        times[i] = t
    held = tuple(sorted(before))
    return FrameGrid(times, key_rate * sections[-1][2], tuple(sections), key_rate, held)


#: A clip may be sampled into at most this many frames, or ``KEYED_FRAMES_FACTOR`` times its
#: densest channel's key count if that is more: 10 minutes at 30 fps is longer than any crowd
#: clip, and a clip keyed more densely than that earns its frames with keys the file holds. Beyond
#: both, a key time is almost surely wrong (a last key at 1e4 s, a first at -1e9 s).
MAX_CLIP_FRAMES = 18_000
KEYED_FRAMES_FACTOR = 4


def frame_grid(clip: Clip, fps: float) -> FrameGrid:
    """The evenly spaced frames of ``clip`` at about ``fps`` frames per second.

    Raises InputError, before allocating anything, when the clip would need more frames than
    :data:`MAX_CLIP_FRAMES` allows (see there).
    """
    duration = clip.duration
    if duration <= 0.0:
        return FrameGrid(np.array([clip.start]), Fraction(0))
    span = clip_span(clip)
    wanted = float(span) * fps
    keys = max((len(c.times) for c in clip.channels), default=0)
    limit = max(MAX_CLIP_FRAMES, KEYED_FRAMES_FACTOR * keys)
    if not wanted < limit:
        raise InputError(
            clip.source or clip.name,
            f"clip '{clip.name}' runs from {clip.start:.6g} s to {clip.end:.6g} s: {wanted:,.0f} frames at "
            f"{fps:g} fps, more than the {limit:,} allowed for a clip with {keys} keys per channel",
            "check its key times, or bake it at a lower --fps",
        )
    intervals = max(1, round(wanted))
    # k · span / N in float64 from exact integers: the frame times of the exact rate
    k = np.arange(intervals + 1, dtype=np.float64)
    times = clip.start + k * span.numerator / (intervals * span.denominator)
    times[-1] = clip.end  # the last pose itself (the span is the keys' to float32 resolution)
    return FrameGrid(np.minimum(times, clip.end), Fraction(intervals) / span)


#: sample_deltas poses a rig without shear as rotations, translations and scales (bonevat.anim.rigid)
#: from this many bone-frames on: below, its one-time setup and per-level numpy calls cost more than
#: the encoders save (a 4-bone rig's clip, a single frame posed for a preview).
RIGID_MIN_BONE_FRAMES = 4096


def sample_deltas(character: Character, clip: Clip, times: np.ndarray) -> np.ndarray:
    """(F, B, 4, 4) float64 mesh-space deltas of every bone at ``times`` (seconds).

    D_j(t) = G_j(t) · IBM_j, the hierarchy posed level by level for every frame at once
    (:func:`~bonevat.anim.pose.local_levels`, :func:`~bonevat.anim.pose.world_levels`); equal to
    posing node by node with :func:`~bonevat.anim.pose.world_matrices` to float64 rounding.

    A rig without shear (:mod:`bonevat.anim.rigid`) is posed as rotations, translations and
    scales instead; its deltas are then a read-only view of component-major (4, 4, B, F) storage
    that carries its rotations and scales to the encoders (:func:`~bonevat.anim.rigid.rigid_parts`).
    """
    pose = _sample(character, clip, times, True)
    return pose.deltas() if isinstance(pose, RigidPose) else pose


def sample_pose(character: Character, clip: Clip, times: np.ndarray) -> np.ndarray | RigidPose:
    """:func:`sample_deltas` for a caller that may not need the deltas' matrices: a rig without
    shear's pose as its parts (a :class:`~bonevat.anim.rigid.RigidPose`, which the encoders take in
    place of the deltas and whose ``deltas()`` gives them), composed by the compiled kernels without
    its matrices (formed at their first use); other rigs' deltas as sample_deltas gives them."""
    return _sample(character, clip, times, False)


def sample_hierarchy(character: Character, clip: Clip, times: np.ndarray) -> np.ndarray:
    """:func:`sample_deltas`' hierarchy path (the one it takes below :data:`RIGID_MIN_BONE_FRAMES`)
    whatever the count of bone-frames: each time's deltas are the same whichever other times are
    posed with it (every operation is per time), so a caller may pose many times at once in place
    of several calls that would each have taken this path."""
    return _sample(character, clip, times, True, rigid_ok=False)


def _sample(character: Character, clip: Clip, times: np.ndarray, matrices: bool, rigid_ok: bool = True):
    sk = character.skeleton
    times = np.asarray(times, dtype=np.float64)
    plan = pose_plan(character.scene, sk.nodes)
    rigid = None
    if rigid_ok and sk.count * len(times) >= RIGID_MIN_BONE_FRAMES:
        rigid = rigid_plan(character.scene, plan, sk.nodes, sk.inverse_binds)
    if rigid is not None and _clip_is_rigid(plan, clip, rigid.slot):
        try:
            pose = rigid_pose(character.scene, clip, times, plan, rigid, sk.count, matrices)
        except NotRigid:
            pose = None
        if pose is not None:
            return pose
    world = world_levels(local_levels(character.scene, clip, times, plan), plan)
    count = len(times)
    out = np.empty((count, sk.count, 4, 4))
    for parts, bones, ibm in _bone_batches(character, plan, count):
        # the world matrices of a batch of levels' bones in one array, then one product with
        # their inverse binds
        rows = max(len(world[level]) for level, _ in parts)
        if len(parts) == 1:
            level, positions = parts[0]
            w = world[level][:, :, positions]
        else:
            w = np.empty((rows, 4, sum(len(p) for _, p in parts), count))
        at = 0
        for level, positions in parts if len(parts) > 1 else ():
            part = world[level][:, :, positions]
            n = len(positions)
            w[: len(part), :, at : at + n] = part
            if len(part) < rows:  # a level stored without its last row (0, 0, 0, 1)
                w[3, :, at : at + n] = np.array([0.0, 0.0, 0.0, 1.0])[:, None, None]
            at += n
        d = affine_product(w, ibm)  # (R, 4, n, T)
        out[:, bones, : len(d)] = np.moveaxis(d, (0, 1, 2, 3), (2, 3, 1, 0))  # → (T, n, R, 4)
        if len(d) == 3:
            out[:, bones, 3] = (0.0, 0.0, 0.0, 1.0)
    return out


def _clip_is_rigid(plan, clip: Clip, slot: dict) -> bool:
    """:func:`~bonevat.anim.rigid.clip_is_rigid` of the clip's channel groups as kept with the plan
    (:func:`~bonevat.anim.rigid.clip_groups`, which the rigid pose reads too)."""
    return clip_is_rigid(clip, slot, clip_groups(plan, clip, slot))


#: sample_deltas multiplies the world matrices of consecutive levels' bones by their inverse
#: binds in one step while the step holds at most this many bone-frames: fewer numpy calls for
#: the small levels near the root, arrays that stay in cache for the large ones.
BATCH_BONE_FRAMES = 8192


def _bone_batches(character: Character, plan, frames: int) -> list:
    """[([(level, positions of its bones in the level)], bone indices (a slice where they run
    in order), their inverse binds (R, 4, n, 1))], made once per skeleton and frame count and
    kept with the plan."""
    sk = character.skeleton
    key = ("bones", frames)
    cached = plan.cache.get(key)
    if cached is not None and cached[0] is sk.inverse_binds:
        return cached[1]
    at = [plan.position[int(n)] for n in sk.nodes]
    batches, parts, bones = [], [], []
    for level in sorted({d for d, _ in at}):
        members = [b for b, (d, _) in enumerate(at) if d == level]
        if parts and (len(bones) + len(members)) * frames > BATCH_BONE_FRAMES:
            batches.append((parts, bones))
            parts, bones = [], []
        parts.append((level, np.array([at[b][1] for b in members], dtype=np.int64)))
        bones += members
    if parts:
        batches.append((parts, bones))
    result = []
    for parts, bones in batches:
        index = np.array(bones, dtype=np.int64)
        ibm = to_components(sk.inverse_binds[index])[..., None]
        if np.array_equal(index, np.arange(index[0], index[0] + len(index))):
            index = slice(int(index[0]), int(index[0]) + len(index))  # a plain slice writes faster
        result.append((parts, index, ibm))
    plan.cache[key] = (sk.inverse_binds, result)
    return result


def rest_deltas(character: Character) -> np.ndarray:
    """(B, 4, 4) deltas of the scene's rest pose (every node at its default transform)."""
    sk = character.skeleton
    return rest_world_matrices(character.scene)[sk.nodes] @ sk.inverse_binds
