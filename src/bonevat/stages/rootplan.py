"""Whether the bake will extract root motion, known before any clip is sampled on its grid.

:func:`bonevat.stages.poses.root_motion_bone` decides from the sampled poses and the encoded skins:
under ``--root-motion auto`` a clip travels when its root's ground motion from the first frame to
the last (:func:`bonevat.rootmotion.travels`) exceeds :data:`~bonevat.rootmotion.TRAVEL_REL` of the
scene diagonal of the rest pose as the *rounded* weights skin it, or its yaw exceeds
:data:`~bonevat.rootmotion.TRAVEL_YAW`. A bake that extracts keeps every clip on even frames (the root
curve's ramp runs on them), so the frame-rate stage's search for sections is wasted work there, and
so is sampling the clips on the sectioned grids and rounding the weights for those poses.

Both ends of that test are known before the grids: every grid's first frame is the clip's start and
its last the clip's end (:func:`bonevat.sample.frame_grid`, :func:`bonevat.sample.sectioned_grid`),
and the rounded weights are unknown but bounded: every decoded weight lies within one step of the
grid its bits give, 1 / (2^bits − 1), of the rig's own (:mod:`bonevat.encode.optweights`, as with
largest remainder), so a rest-pose vertex Σ q_i R_i x moves from the rig's Σ w_i R_i x by at most
Σ_i |q_i − w_i| |R_i x| ≤ step · Σ_i |R_i x|, every corner of the rest pose's bounding box by at most
the largest of those per coordinate, and its diagonal by at most 2√3 times it.
:func:`extracts_for_certain` says True only where the test holds for every diagonal within that
bound (the yaw test needs none: two frames give the end's yaw within (−π, π], which the whole
grid's unwrapped yaw equals modulo 2π, so it is at least as far from 0 when that is over
:data:`~bonevat.rootmotion.TRAVEL_YAW`), with a relative slack of :data:`SLACK` for the float64
rounding of the two sampling paths; where it says False the bake proceeds as it would without it
(sections measured, the decision made after sampling).
"""

from __future__ import annotations

import numpy as np

from bonevat.accuracy import VertexSet, skin_in_blocks
from bonevat.baked import BakeOptions
from bonevat.rig import Character
from bonevat.rootmotion import TRAVEL_REL, TRAVEL_YAW, root_bone, root_params
from bonevat.sample import rest_deltas, sample_deltas

#: Relative slack on both sides of the travel test: the two frames sampled alone may take another
#: sampling path than the whole grid (:data:`bonevat.sample.RIGID_MIN_BONE_FRAMES`), equal to
#: float64 rounding, far below this.
SLACK = 1.0e-6


def extracts_for_certain(options: BakeOptions, character: Character, clips, probe: VertexSet) -> bool:
    """True when the bake is sure to extract root motion whatever rounding its weights get:
    ``--root-motion extract``, or ``auto`` with a clip that travels by more than the test's
    threshold at the largest scene diagonal the rounding allows (see the module's docstring).
    probe : every vertex with its rig weights (:func:`bonevat.stages.skins.rig_influences`)."""
    if options.root_motion == "keep" or options.mode == "vertex":
        return False
    if options.root_motion == "extract":
        return True
    if not len(probe.positions):
        return False
    sk = character.skeleton
    root = root_bone(sk.parents)
    largest = _largest_diagonal(probe, rest_deltas(character), options.weight_bits)
    for clip in clips:
        if clip.duration <= 0.0:
            continue
        ends = sample_deltas(character, clip, np.array([clip.start, clip.end]))
        x, z, yaw = root_params(ends[:, root], sk.pivots[root])[-1]
        if abs(yaw) > TRAVEL_YAW * (1.0 + SLACK) or np.hypot(x, z) > TRAVEL_REL * largest * (1.0 + SLACK):
            return True
    return False


def _largest_diagonal(probe: VertexSet, rest: np.ndarray, bits: int) -> float:
    """An upper bound on the rest pose's diagonal as any rounding of the probe's weights to ``bits``
    within one step skins it."""
    world = skin_in_blocks(probe.positions, probe.bones, probe.weights, rest)
    diagonal = float(np.linalg.norm(world.max(0) - world.min(0)))
    homo = np.concatenate([probe.positions, np.ones((len(probe.positions), 1))], axis=1)
    moved = np.einsum("vkij,vj->vki", rest[probe.bones][..., :3, :], homo)  # (V, 4, 3): R_i x
    reach = np.abs(moved).sum(axis=1)  # (V, 3): Σ_i |R_i x| per axis
    step = (1.0 + SLACK) / (2**bits - 1)  # the decoded weights' float32 rounding within the slack
    shift = step * float(reach.max())
    return diagonal + 2.0 * np.sqrt(3.0) * shift
