"""Stages 3 and 5: every bone sampled at every frame, and the root's ground motion taken out.

:func:`sample` poses the rig; :func:`extract_root_motion` decides whether the bake extracts root
motion (``--root-motion``, :mod:`bonevat.rootmotion`) and, where it does, leaves the bones in place
and the ground motion in one curve per clip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonevat.accuracy import VertexSet, skin_in_blocks
from bonevat.baked import BakeOptions
from bonevat.rig import Character
from bonevat.rootmotion import RootCurve, in_place, root_bone, root_curve, root_params, travels
from bonevat.sample import sample_deltas
from bonevat.stages.grids import ClipGrid
from bonevat.stages.skins import Skins


@dataclass
class Poses:
    """Per clip, (F, B, 4, 4) mesh-space deltas as the texture stores them (in place when the bake
    extracts root motion); the root bone and its curve per clip when it does, else None / []."""

    deltas: list[np.ndarray]
    root: int | None
    curves: list[RootCurve]


def sample(character: Character, clips, grids: list[ClipGrid]) -> list[np.ndarray]:
    """(F, B, 4, 4) float64 deltas of every clip at its grid's frames."""
    return [sample_deltas(character, c, g.grid.times) for c, g in zip(clips, grids, strict=True)]


def extract_root_motion(
    options: BakeOptions, character: Character, sampled: list[np.ndarray], skins: Skins
) -> Poses:
    """The poses the texture stores: ``sampled`` as they are, or in place with the root curves."""
    sk = character.skeleton
    root = root_motion_bone(options, sk, sampled, skins.scene_diagonal)
    if root is None:
        return Poses(sampled, None, [])
    gap = options.tolerances.loop_gap_rel * skins.scene_diagonal
    deltas, curves = [], []
    for d in sampled:
        moved, curve = _extract(d, root, sk.pivots, skins.vertices, gap)
        deltas.append(moved)
        curves.append(curve)
    return Poses(deltas, root, curves)


def root_motion_bone(options: BakeOptions, sk, sampled: list[np.ndarray], scene_diag: float) -> int | None:
    """The bone whose ground motion is extracted, or None to keep root motion in the bones: keep,
    the vertex baseline, or auto where no clip travels (:func:`bonevat.rootmotion.travels`)."""
    if options.root_motion == "keep" or options.mode == "vertex":
        return None
    root = root_bone(sk.parents)
    if options.root_motion == "auto" and not any(
        travels(root_params(d[:, root], sk.pivots[root]), scene_diag) for d in sampled
    ):
        return None
    return root


def _extract(deltas, root: int, pivots, vs: VertexSet, gap_tolerance: float):
    """In-place deltas of a clip and its root curve; closed as the bake judges it (the loop gap of
    the exact skins of the first and last in-place frames)."""
    params = root_params(deltas[:, root], pivots[root])
    moved = in_place(deltas, params)
    ends = skin_in_blocks(vs.positions, vs.bones, vs.weights, moved[[0, -1]])
    gap = float(np.linalg.norm(ends[1] - ends[0], axis=1).max()) if len(vs.positions) else 0.0
    closed = len(deltas) > 1 and gap <= gap_tolerance
    return moved, root_curve(params, closed)
