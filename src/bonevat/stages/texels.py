"""Stage 6: the poses encoded as the mode's texels, laid out in one texture (float64 still)."""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from bonevat.baked import BakeOptions
from bonevat.encode.bones import ENCODERS
from bonevat.encode.texture import TextureLayout, TextureTooLarge, assemble, plan_texture
from bonevat.errors import InputError
from bonevat.rig import Character
from bonevat.rootmotion import slot_texels
from bonevat.stages.poses import Poses


@dataclass
class Texels:
    """The texture before rounding. texels : per clip (F, S, T, 4) float64, S slots (the bones,
    then the root curve's slot when there is one); fits : per clip, the encoder's fit record;
    image : the assembled (H, W, 4) float64 texture."""

    layout: TextureLayout
    texels: list[np.ndarray]
    fits: list
    image: np.ndarray


def plan(options: BakeOptions, character: Character, frames: int, extra_slots: int = 0) -> TextureLayout:
    """The texture layout for ``frames`` rows; InputError when it does not fit ``--max-size``."""
    vertices = sum(len(bp.positions) for m in character.meshes for bp in m.primitives)
    slots = vertices if options.mode == "vertex" else character.skeleton.count
    try:
        return plan_texture(options.mode, slots + extra_slots, frames, options.max_size)
    except TextureTooLarge as exc:
        raise InputError(
            character.scene.path, str(exc), "raise --max-size, lower --fps or bake fewer clips"
        ) from None


def fits(options: BakeOptions, character: Character, frames: int, extra_slots: int = 1) -> bool:
    """Whether ``frames`` rows fit ``--max-size`` (with room for a root-motion slot by default,
    which the bake may add later)."""
    try:
        plan(options, character, frames, extra_slots)
    except InputError:
        return False
    return True


def encode_texels(options: BakeOptions, character: Character, poses: Poses) -> Texels:
    """Every clip's texels, the root curve in its slot, assembled with the pivots."""
    frames = sum(len(d) for d in poses.deltas)
    layout = plan(options, character, frames, 0 if poses.root is None else 1)
    pivots = character.skeleton.pivots
    if options.mode == "vertex":
        from bonevat.bake import rig_vertices

        encode = rig_vertices(character).encoder()
    else:
        encode = ENCODERS[options.mode]
    texels, fits = [], []
    with _progress(options, frames, "encoding") as bar:
        for i, deltas in enumerate(poses.deltas):
            tx, fit = encode(deltas, pivots)
            if poses.root is not None:
                tx = np.concatenate([tx, slot_texels(poses.curves[i].residual, tx.shape[2])], axis=1)
            texels.append(tx)
            fits.append(fit)
            bar.update(len(deltas))
    slot_pivots = pivots
    if poses.root is not None:
        slot_pivots = np.vstack([pivots, np.zeros((layout.bones - len(pivots), 3))])
    return Texels(layout, texels, fits, assemble(layout, slot_pivots, np.concatenate(texels)))


def _progress(options: BakeOptions, total: int, desc: str):
    from tqdm import tqdm

    enabled = options.progress and sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, disable=not enabled, leave=False)
