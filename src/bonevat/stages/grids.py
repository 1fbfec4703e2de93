"""Stage 2: each clip's frame grid.

``--fps N`` forces one rate on every clip (:func:`forced_grids`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bonevat.model import Clip
from bonevat.sample import FrameGrid, frame_grid


@dataclass(frozen=True)
class ClipGrid:
    """Where one clip is sampled and why at that rate.

    how : "forced" (``--fps``), "keys" (a multiple of the source's even key rate) or "even" (the
    keys are not evenly spaced: a multiple of :data:`UNEVEN_BASE_RATE`); key_rate : keys per second
    when evenly spaced, else None; multiple : the grid's rate over its base rate; capped : the
    multiple the midpoint budget asked for was beyond the cap; midpoint : the measured
    interpolation error halfway between frames at the chosen rate ({"max", "p99"} of the worst
    mesh, relative to its diagonal), None when not measured; reason : the choice in words.
    """

    grid: FrameGrid
    how: str
    key_rate: float | None = None
    multiple: int = 1
    capped: bool = False
    midpoint: dict | None = field(default=None)
    reason: str = ""


def forced_grids(clips: list[Clip], fps: float) -> list[ClipGrid]:
    """Every clip at ``fps``."""
    return [ClipGrid(frame_grid(c, fps), "forced", reason=f"--fps {fps:g}") for c in clips]
