"""Frames placed where a clip's motion needs them: a few sections of even frames on the key grid.

An even grid must be fine enough for the clip's fastest instant: a punch whose fist whips round in
two key intervals gets thirty frames per key for the whole clip. A clip on a key grid may instead
hold up to :data:`MAX_SECTIONS` sections, each a run of whole key intervals with its own frames per
key (``(K, F, m)``: from key interval K on, frame F on key K, m frame intervals per key). A shader
finds its section among the clip's few constants (no texel fetched) and its frame as on an even
grid; :class:`bonevat.decode.ClipRows` is the specification.

The sections are chosen from the even multiple m the rate search found within budget
(:mod:`bonevat.stages.grids`): each block of key intervals is measured at m, and since the
interpolation error falls as the square of the frame interval, a block whose share of the budget
is r needs about ⌈m·√r⌉ frames per key; the sections that cover those needs with the fewest
frames are found by dynamic programming, and the sectioned grid is measured as the even one was
(every midpoint, max and p99 of every mesh). Where it is over budget the sections holding the
worst blocks gain frames, measured again, at most :data:`REFINE_STEPS` times; the even grid stays
where sections would not save frames or do not get within budget.

The rate search's default (:func:`predicted_sections`) starts from the key grid itself instead,
one frame per key, before any even multiple is searched: every vertex's error in every block is
measured there, and the square law predicts each at any frames per key, so the whole grid's max
and p99 of any sections (each vertex's worst over the blocks) are predicted without sampling them.
The blocks that decide a predicted excess gain frames until the prediction is within budget; only
then is a grid sampled and measured, and its measure decides. On bench_bake.py's library half of
the clips' first predicted grid measures within budget and most of the rest the second.
"""

from __future__ import annotations

import math

import numpy as np

from bonevat.jit import use_kernels
from bonevat.kernels.sections import programme
from bonevat.keyrate import key_grid
from bonevat.model import Clip
from bonevat.sample import MAX_SECTIONS, FrameGrid, sectioned_grid

#: Sections are runs of whole blocks; a clip has at most this many blocks of key intervals.
MAX_BLOCKS = 256
#: Measure-and-raise rounds before the even grid is kept.
REFINE_STEPS = 4
#: Sections are kept only when they save at least this share of the even grid's frames.
MIN_SAVING = 0.1


def best_sections(need: np.ndarray, widths: np.ndarray, limit: int = MAX_SECTIONS) -> list[tuple[int, int]]:
    """[(first block, multiple)]: at most ``limit`` runs of blocks covering every block, each run at
    the largest ``need`` among its blocks, with the fewest frames Σ width · multiple."""
    n = len(need)
    # compiled where the bake's kernels are (a few microseconds against a millisecond of numpy steps)
    if use_kernels(0) and np.issubdtype(np.asarray(need).dtype, np.integer):
        cost, back = programme(need, widths, limit)  # the same choices, compiled
        return _runs(cost, back, need)
    cum = np.concatenate([[0], np.cumsum(widths)])
    inf = float("inf")
    cost = np.full((limit + 1, n + 1), inf)
    back = np.zeros((limit + 1, n + 1), dtype=np.int64)
    cost[0, 0] = 0.0
    for i in range(1, n + 1):
        # runs (j, i]: their largest need, for every j < i at once
        run_max = np.maximum.accumulate(need[:i][::-1])[::-1]
        run = (cum[i] - cum[:i]) * run_max
        # every count of runs at once: s runs to i from s − 1 runs to some j < i (columns before i)
        total = cost[:limit, :i] + run
        j = np.argmin(total, axis=1)  # the first smallest, as per row
        cost[1:, i], back[1:, i] = total[np.arange(limit), j], j
    return _runs(cost, back, need)


def _runs(cost: np.ndarray, back: np.ndarray, need: np.ndarray) -> list[tuple[int, int]]:
    """The runs of :func:`best_sections`' programme: the fewest frames over every count of runs."""
    n = cost.shape[1] - 1
    s = int(np.argmin(cost[:, n]))
    out, i = [], n
    while i > 0:
        j = int(back[s, i])
        out.append((j, int(need[j:i].max())))
        i, s = j, s - 1
    return out[::-1]


def block_starts(intervals: int) -> np.ndarray:
    """First key interval of each block: whole key intervals, at most :data:`MAX_BLOCKS` blocks."""
    size = max(1, math.ceil(intervals / MAX_BLOCKS))
    return np.arange(0, intervals, size)


def choose_sections(clip: Clip, multiple: int, measure_blocks, measure) -> FrameGrid | None:
    """A sectioned grid within budget with fewer frames than the even grid at ``multiple``, else
    None. measure_blocks(grid, starts) → (blocks,) share of the budget per block of key intervals
    from ``starts`` (the worst of max and p99 over its midpoints, per mesh); measure(grid) → share
    of the budget of the whole grid (≤ 1: within)."""
    kg = key_grid(clip)
    if kg is None or multiple < 2 or kg.intervals < 2:
        return None
    starts = block_starts(kg.intervals)
    even = sectioned_grid(clip, kg.rate, kg.intervals, [(0, multiple)])
    need = square_law(multiple, measure_blocks(even, starts), multiple)
    return _refined(clip, starts, need, multiple, even.count, measure_blocks, measure)


def predicted_sections(
    clip: Clip, ceiling: int, even_frames: int, measure_blocks, measure
) -> FrameGrid | None:
    """Sections predicted from the key grid itself (one frame per key), then measured.

    Each vertex's worst error in each block is measured at one frame per key; the square law
    predicts it at any frames per key, so the whole grid's max and p99 of any sections are predicted
    without sampling them (:func:`_predicted_runs`). The sections predicted within budget with the
    fewest frames are measured; where they measure over, the prediction starts again from their
    own blocks' errors, at most :data:`REFINE_STEPS` grids measured. The grid measured within
    budget with at most (1 − MIN_SAVING) · ``even_frames`` frames, else None. measure_blocks(grid,
    starts) → the errors per vertex and block (:class:`bonevat.stages.grids.BlockErrors`: ``share``
    (blocks,), ``scaled(factors)`` → the whole grid's share and the blocks deciding it);
    measure(grid) → the whole grid's share of the budget as measured (≤ 1: within), at most
    ``ceiling`` frames per key."""
    kg = key_grid(clip)
    if kg is None or ceiling < 2 or kg.intervals < 2:
        return None
    starts = block_starts(kg.intervals)
    widths = np.diff(np.concatenate([starts, [kg.intervals]]))
    grid = sectioned_grid(clip, kg.rate, kg.intervals, [(0, 1)])
    jumps = len(grid.held)  # each STEP jump held by a frame pair takes a section of its own
    limit = max(1, MAX_SECTIONS - jumps)
    at = np.ones(len(starts), dtype=np.int64)
    errors = measure_blocks(grid, starts)
    need = square_law(at, errors.share, ceiling)
    for _ in range(REFINE_STEPS):
        runs = _predicted_runs(errors, at, need, widths, limit, ceiling)
        per = _per_block(runs, len(need))
        if int(widths @ per) + jumps + 1 > (1 - MIN_SAVING) * even_frames:
            return None
        grid = sectioned_grid(clip, kg.rate, kg.intervals, [(int(starts[j]), m) for j, m in runs])
        if measure(grid) <= 1.0:
            return grid
        at, errors = per, measure_blocks(grid, starts)
        need = np.maximum(square_law(at, errors.share, ceiling), at)
    return None


#: The most raises :func:`_predicted_runs` predicts before a grid is measured.
PREDICT_STEPS = 64


def _predicted_runs(errors, at, need, widths, limit, ceiling) -> list[tuple[int, int]]:
    """The sections (:func:`best_sections`) covering ``need`` per block, the blocks deciding the
    predicted whole grid's excess raised a frame per key over their section's at a time until the
    prediction is within budget (or no deciding block can rise under ``ceiling``). errors : the
    blocks' errors measured at ``at`` frames per key, each predicted at m frames per key as
    (at / m)² times that."""
    for _ in range(PREDICT_STEPS):
        runs = best_sections(need, widths, limit)
        per = _per_block(runs, len(need))
        ratio, deciding = errors.scaled((at / per) ** 2)
        rise = deciding & (per < ceiling)
        if ratio <= 1.0 or not rise.any():
            return runs
        need = np.where(rise, per + 1, need)
    return runs


def _per_block(runs: list[tuple[int, int]], blocks: int) -> np.ndarray:
    """(blocks,) each block's frames per key under ``runs`` [(first block, multiple)]."""
    firsts = [j for j, _ in runs] + [blocks]
    return np.repeat([m for _, m in runs], np.diff(firsts)).astype(np.int64)


def square_law(at, share: np.ndarray, ceiling: int) -> np.ndarray:
    """(blocks,) int64: frames per key ⌈at · √share⌉ in [1, ceiling], the interpolation error falling
    as the square of the frame interval from ``at`` frames per key (a number or per block)."""
    need = np.ceil(np.asarray(at) * np.sqrt(np.maximum(share, 0.0)))
    return np.clip(need, 1, ceiling).astype(np.int64)


def _refined(clip, starts, need, ceiling, even_frames, measure_blocks, measure) -> FrameGrid | None:
    """The sections of ``need`` per block, measured and raised until within budget (at most
    :data:`REFINE_STEPS` times, each block at most ``ceiling``), while they hold at most
    (1 − MIN_SAVING) · ``even_frames`` frames; else None."""
    kg = key_grid(clip)
    widths = np.diff(np.concatenate([starts, [kg.intervals]]))
    jumps = len(sectioned_grid(clip, kg.rate, kg.intervals, [(0, 1)]).held)
    for _ in range(REFINE_STEPS):
        runs = best_sections(need, widths, max(1, MAX_SECTIONS - jumps))
        ends = [r[0] for r in runs[1:]] + [len(need)]
        frames = int(sum(widths[j:k].sum() * m for (j, m), k in zip(runs, ends, strict=True)))
        if frames + jumps + 1 > (1 - MIN_SAVING) * even_frames:
            return None
        grid = sectioned_grid(clip, kg.rate, kg.intervals, [(int(starts[j]), m) for j, m in runs])
        if measure(grid) <= 1.0:
            return grid
        # raise the blocks over their share, as the square law says, and at least by one
        share = measure_blocks(grid, starts)
        at = np.repeat([m for _, m in runs], np.diff([j for j, _ in runs] + [len(need)]))
        raise_to = np.ceil(at * np.sqrt(np.maximum(share, 1e-30)))
        over = share > 1.0
        if not over.any():  # within per block, over as a whole (the p99 of every block's worst)
            over = share >= np.sort(share)[-max(1, len(share) // 10)]
        need = np.where(over, np.minimum(np.maximum(raise_to, at + 1), ceiling), need).astype(np.int64)
    return None
