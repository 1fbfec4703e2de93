"""Placing rows of texels into one texture: a pivot row, then every clip's frames, stacked.

A row holds one frame of every bone (``texels_per_bone`` texels each). When the rows exceed the
largest allowed dimension they wrap into further column blocks, side by side::

    block = row // height        y = row % height
    x = block * texels_per_bone * bones + texels_per_bone * bone + k
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonevat.encode.layout import FIRST_FRAME_ROW, PIVOT_ROW, TEXEL_LAYOUTS


class TextureTooLarge(ValueError):
    """The texels do not fit in a texture of the largest allowed size."""


@dataclass(frozen=True)
class TextureLayout:
    """Geometry and addressing of a bone texture."""

    mode: str
    bones: int
    rows: int
    height: int
    blocks: int

    @property
    def texels_per_bone(self) -> int:
        return TEXEL_LAYOUTS[self.mode].texels_per_bone

    @property
    def block_width(self) -> int:
        return self.texels_per_bone * self.bones

    @property
    def width(self) -> int:
        return self.blocks * self.block_width

    def address(self, row, bone, k=0):
        """Integer texel coordinates (x, y) of texel k of ``bone`` in ``row`` (arrays broadcast)."""
        row = np.asarray(row)
        x = (row // self.height) * self.block_width + self.texels_per_bone * np.asarray(bone) + k
        return x, row % self.height

    def to_dict(self) -> dict:
        return {
            "texels_per_bone": self.texels_per_bone,
            "rows": self.rows,
            "height": self.height,
            "blocks": self.blocks,
            "block_width": self.block_width,
            "pivot_row": PIVOT_ROW if TEXEL_LAYOUTS[self.mode].pivot else None,
            "x": "(row // height) * block_width + texels_per_bone * bone + k",
            "y": "row % height",
        }


def plan_texture(mode: str, bones: int, frames: int, max_size: int) -> TextureLayout:
    """The smallest layout for ``frames`` rows of ``bones`` bones within ``max_size`` texels."""
    rows = FIRST_FRAME_ROW + frames
    height = min(rows, max_size)
    blocks = -(-rows // height)
    layout = TextureLayout(mode, bones, rows, height, blocks)
    if layout.width > max_size:
        slots = "vertices" if mode == "vertex" else "bones"
        raise TextureTooLarge(
            f"{bones} {slots} × {rows} rows need a {layout.width}×{height} texture, over the "
            f"largest dimension {max_size}"
        )
    return layout


def assemble(layout: TextureLayout, pivots: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Write the pivot row and frame rows into a (height, width, 4) float64 image.

    pivots : (B, 3); frames : (R, B, T, 4) texels of every frame of every clip, in row order.
    """
    image = np.zeros((layout.height, layout.width, 4))
    bone = np.arange(layout.bones)
    if TEXEL_LAYOUTS[layout.mode].pivot:
        x, y = layout.address(PIVOT_ROW, bone)
        image[y, x, :3] = pivots
        image[y, x, 3] = 1.0
    rows = FIRST_FRAME_ROW + np.arange(len(frames))
    for k in range(layout.texels_per_bone):
        x, y = layout.address(rows[:, None], bone[None, :], k)
        image[y, x] = frames[:, :, k]
    return image
