"""Placing rows of texels into one texture: a pivot row, then every clip's frames, stacked.

A *row* is one frame of every slot (a bone, or a vertex in ``vertex`` mode), each slot's
``texels_per_bone`` texels side by side. When a row is wider than the largest allowed dimension it
is cut into ``rows_per_frame`` texture lines of ``slots_per_row`` whole slots (a slot's texels
never straddle two lines); lines stack downwards and, past the largest dimension, wrap into further
column blocks side by side. :data:`ADDRESSING` spells out that arithmetic once: the encoder and the
decoder evaluate it, the metadata writes it, the shader generator translates it into each language.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from bonevat.encode.layout import FIRST_FRAME_ROW, PIVOT_ROW, TEXEL_LAYOUTS


class TextureTooLarge(ValueError):
    """The texels do not fit in a texture of the largest allowed size."""


#: Texel (x, y) of texel ``k`` of slot ``bone`` in ``row``, as integer statements over the
#: ``texture.layout`` keys of bonevat.json (``//`` divides non-negative integers). ``split`` is the
#: general layout; ``one_row`` is its arithmetic where a whole row fits one texture line
#: (rows_per_frame = 1, so part = 0), as in most bakes: one division per row, shared by every bone,
#: and two multiply-adds per texel. ``split`` divides per bone and per (bone, row) instead: the same
#: fetches, about 60 more SPIR-V instructions per vertex (docs/shaders.md).
ADDRESSING: dict[str, tuple[tuple[str, str], ...]] = {
    "one_row": (
        ("block", "row // height"),
        ("x", "block * block_width + texels_per_bone * bone + k"),
        ("y", "row - block * height"),
    ),
    "split": (
        ("part", "bone // slots_per_row"),
        ("tex_row", "row * rows_per_frame + part"),
        ("block", "tex_row // height"),
        ("x", "block * block_width + texels_per_bone * (bone - part * slots_per_row) + k"),
        ("y", "tex_row - block * height"),
    ),
}
#: The layout constants the statements read, as named in bonevat.json and (``BV_`` + upper case)
#: in the shaders.
ADDRESS_CONSTANTS = ("height", "block_width", "texels_per_bone", "slots_per_row", "rows_per_frame")


def _inline(statements: tuple[tuple[str, str], ...], name: str) -> str:
    """The closed form of ``name``: earlier temporaries substituted, parenthesised."""
    exprs: dict[str, str] = {}
    for target, expr in statements:
        for tmp, value in exprs.items():
            expr = re.sub(rf"\b{tmp}\b", f"({value})", expr)
        exprs[target] = expr
    return exprs[name]


@dataclass(frozen=True)
class TextureLayout:
    """Geometry and addressing of a bone texture.

    bones : slots of a frame (bones, or vertices for ``vertex``); rows : the pivot row and every
    frame; height : texture lines per column block; blocks : column blocks side by side
    slots_per_row : slots in one texture line (0: all of them, one line per frame)
    """

    mode: str
    bones: int
    rows: int
    height: int
    blocks: int
    slots_per_row: int = 0

    def __post_init__(self):
        if not self.slots_per_row:
            object.__setattr__(self, "slots_per_row", self.bones)

    @classmethod
    def from_dict(cls, mode: str, lay: dict) -> TextureLayout:
        """The layout of a ``texture.layout`` metadata object (see :meth:`to_dict`)."""
        slots = lay.get("slots", lay["block_width"] // lay["texels_per_bone"])
        return cls(mode, slots, lay["rows"], lay["height"], lay["blocks"], lay.get("slots_per_row", 0))

    @property
    def texels_per_bone(self) -> int:
        return TEXEL_LAYOUTS[self.mode].texels_per_bone

    @property
    def rows_per_frame(self) -> int:
        """Texture lines one row spans."""
        return -(-self.bones // self.slots_per_row)

    @property
    def lines(self) -> int:
        """Texture lines in all, over every column block."""
        return self.rows * self.rows_per_frame

    @property
    def block_width(self) -> int:
        return self.texels_per_bone * self.slots_per_row

    @property
    def width(self) -> int:
        return self.blocks * self.block_width

    @property
    def addressing(self) -> str:
        """Key of :data:`ADDRESSING` this layout is addressed by."""
        return "one_row" if self.rows_per_frame == 1 else "split"

    @property
    def statements(self) -> tuple[tuple[str, str], ...]:
        return ADDRESSING[self.addressing]

    @property
    def constants(self) -> dict[str, int]:
        return {name: int(getattr(self, name)) for name in ADDRESS_CONSTANTS}

    def address(self, row, bone, k=0):
        """Integer texel coordinates (x, y) of texel k of ``bone`` in ``row`` (arrays broadcast)."""
        env: dict = {"row": np.asarray(row), "bone": np.asarray(bone), "k": np.asarray(k), **self.constants}
        for target, expr in self.statements:
            env[target] = eval(expr, {"__builtins__": {}}, env)  # the fixed ADDRESSING table
        return env["x"], env["y"]

    def to_dict(self) -> dict:
        return {
            "slots": self.bones,
            "texels_per_bone": self.texels_per_bone,
            "slots_per_row": self.slots_per_row,
            "rows_per_frame": self.rows_per_frame,
            "rows": self.rows,
            "height": self.height,
            "blocks": self.blocks,
            "block_width": self.block_width,
            "pivot_row": PIVOT_ROW if TEXEL_LAYOUTS[self.mode].pivot else None,
            "address": [f"{target} = {expr}" for target, expr in self.statements],
            "x": _inline(self.statements, "x"),
            "y": _inline(self.statements, "y"),
        }


def _stacked(mode: str, bones: int, rows: int, slots_per_row: int, max_size: int) -> TextureLayout:
    """Rows cut into lines of ``slots_per_row`` slots, lines stacked into blocks of max_size."""
    lines = rows * -(-bones // slots_per_row)
    height = min(lines, max_size)
    return TextureLayout(mode, bones, rows, height, -(-lines // height), slots_per_row)


def plan_texture(mode: str, bones: int, frames: int, max_size: int) -> TextureLayout:
    """The layout for ``frames`` rows of ``bones`` slots (plus the pivot row) within ``max_size``.

    A row stays in one texture line whenever that fits (the shaders' cheapest addressing);
    otherwise rows are cut into the fewest lines that give the smallest texture. Every
    ``rows × bones`` slots that ``max_size`` lines of ``max_size // texels_per_bone`` slots can
    hold are placed (in the worst case one slot per line); more raise TextureTooLarge.
    """
    rows = FIRST_FRAME_ROW + frames
    per_slot = TEXEL_LAYOUTS[mode].texels_per_bone
    one = _stacked(mode, bones, rows, bones, max_size)
    if one.width <= max_size:
        return one
    best, seen = None, set()
    for parts in range(2, bones + 1):
        n = -(-bones // parts)
        if n > max_size // per_slot or n in seen:
            continue
        seen.add(n)
        lay = _stacked(mode, bones, rows, n, max_size)
        if lay.width <= max_size and (best is None or lay.width * lay.height < best.width * best.height):
            best = lay
    if best is None:
        capacity = max_size * (max_size // per_slot)  # slots: one line holds whole slots only
        need = max_size
        while need * (need // per_slot) < rows * bones:
            need *= 2
        slots = "vertices" if mode == "vertex" else "bones"
        raise TextureTooLarge(
            f"{rows} rows × {bones} {slots} × {per_slot} texels need {rows * bones * per_slot:,} "
            f"texels; a {max_size}×{max_size} texture holds {capacity * per_slot:,} in whole "
            f"{per_slot}-texel slots (--max-size {need} would hold them)"
        )
    return best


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
