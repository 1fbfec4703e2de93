"""Sampling clips into per-frame delta transforms D_j(t) = G_j(t) · IBM_j.

Frames are spaced evenly from a clip's first keyframe to its last: ``frames = round(duration ·
fps) + 1``, so the first frame is the first pose and the last frame the last pose, exactly. The
effective rate ``(frames - 1) / duration`` is stored per clip; it differs from the requested fps by
less than half a frame over the clip. Looping playback wraps from the last frame to the first, so a
clip whose last pose repeats its first loops seamlessly without an extra wrap row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonevat.anim.pose import (
    affine_product,
    local_levels,
    pose_plan,
    rest_world_matrices,
    to_components,
    world_levels,
)
from bonevat.errors import InputError
from bonevat.model import Clip
from bonevat.rig import Character


@dataclass(frozen=True)
class FrameGrid:
    """Where a clip is sampled. times : (F,) float64 seconds, clip-absolute; rate : frames per second."""

    times: np.ndarray
    rate: float

    @property
    def count(self) -> int:
        return len(self.times)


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
        return FrameGrid(np.array([clip.start]), 0.0)
    wanted = duration * fps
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
    times = clip.start + duration * np.arange(intervals + 1) / intervals
    return FrameGrid(times, intervals / duration)


def sample_deltas(character: Character, clip: Clip, times: np.ndarray) -> np.ndarray:
    """(F, B, 4, 4) float64 mesh-space deltas of every bone at ``times`` (seconds).

    D_j(t) = G_j(t) · IBM_j, the hierarchy posed level by level for every frame at once
    (:func:`~bonevat.anim.pose.local_levels`, :func:`~bonevat.anim.pose.world_levels`); equal to
    posing node by node with :func:`~bonevat.anim.pose.world_matrices` to float64 rounding.
    """
    sk = character.skeleton
    times = np.asarray(times, dtype=np.float64)
    plan = pose_plan(character.scene, sk.nodes)
    levels = _bones_by_level(character, plan)
    out = np.empty((len(times), sk.count, 4, 4))
    world = world_levels(local_levels(character.scene, clip, times, plan), plan)
    for level, bones, positions, ibm in levels:
        d = affine_product(world[level][:, :, positions], ibm)  # (R, 4, n, T or 1)
        rows = len(d)
        # (R, 4, n, T) → (T, n, R, 4)
        out[:, bones, :rows] = np.moveaxis(d, (0, 1, 2, 3), (2, 3, 1, 0))
        if rows == 3:
            out[:, bones, 3] = (0.0, 0.0, 0.0, 1.0)
    return out


def _bones_by_level(character: Character, plan) -> list:
    """[(level, bone indices, their positions in the level, their inverse binds (R, 4, n, 1))],
    made once per skeleton and kept with the plan."""
    sk = character.skeleton
    cached = plan.cache.get("bones")
    if cached is not None and cached[0] is sk.inverse_binds:
        return cached[1]
    at = [plan.position[int(n)] for n in sk.nodes]
    out = []
    for level in sorted({d for d, _ in at}):
        bones = np.array([b for b, (d, _) in enumerate(at) if d == level], dtype=np.int64)
        positions = np.array([at[b][1] for b in bones], dtype=np.int64)
        if len(bones) and np.array_equal(bones, np.arange(bones[0], bones[0] + len(bones))):
            bones = slice(int(bones[0]), int(bones[0]) + len(bones))  # a plain slice writes faster
        out.append((level, bones, positions, to_components(sk.inverse_binds[bones])[..., None]))
    plan.cache["bones"] = (sk.inverse_binds, out)
    return out


def rest_deltas(character: Character) -> np.ndarray:
    """(B, 4, 4) deltas of the scene's rest pose (every node at its default transform)."""
    sk = character.skeleton
    return rest_world_matrices(character.scene)[sk.nodes] @ sk.inverse_binds
