"""Stage 2: each clip's frame grid, its rate chosen by measurement.

A shader blends two stored frames; halfway between them it is furthest from the rig, because the
rig's hierarchy does not move on the straight line between two samples and because a key the grid
misses leaves a corner the blend cuts. So the default rate of a clip is chosen where that error is
measured:

* the **base rate** is the source's key rate, exact, when its keys lie on an even grid (one key
  per frame of a DCC's 24, 25, 30, 37.5 or 30000/1001 fps timeline, found by
  :func:`bonevat.keyrate.key_grid`: frames on the keys never miss a corner), else
  :data:`UNEVEN_BASE_RATE`;
* the **multiple** is the smallest whose midpoint error fits the interpolation budget for every
  mesh (``Tolerances.interpolation_rel`` on the largest vertex, ``interpolation_p99_rel`` on the
  99th percentile, each relative to the mesh's diagonal), found by measuring at 1, then where the
  error's fall with the square of the frame interval says it fits, then one more at a time; it is
  capped at :data:`MAX_CLIP_RATE` and at the frames a clip may have
  (:data:`bonevat.sample.MAX_CLIP_FRAMES`), and a clip whose cap binds is reported;
* the **frame budget** of the character is what :data:`MAX_RATE` gives every clip (each clip's
  frames at 240/s, or at its key rate where that is faster): a fast clip may take the frames its
  slow neighbours leave unused, up to :data:`MAX_CLIP_RATE`, but the texture never holds more frames
  than a 240/s cap on every clip would write; over it, the fastest clips step down until it holds
  (:func:`fit_budget`), reported as capped. Where the chosen frames do not fit ``--max-size`` the
  largest multiples step down until they do (:func:`fit_texture`), reported the same way.

Where the motion needs many frames in a few key intervals only, the clip's frames go in sections
(:mod:`bonevat.stages.sections`): runs of whole key intervals with their own multiples, kept where
they save frames and measure within the same budget (not for bakes that extract root motion). A
clip on a key grid over budget at one frame per key goes to sections first: every vertex's error is
measured per block of key intervals at one frame per key, the square law predicts the whole grid's
max and p99 for any sections from those, and only the sections predicted within budget with the
fewest frames are sampled and measured (:func:`bonevat.stages.sections.predicted_sections`; where
they measure over, predicted again from their own blocks). The even multiple is then searched only
where sections do not save frames over the square law's aim, and for a sectioned clip only when a
bake asks for its even grid (:attr:`ClipGrid.uniform`); where the even multiple measured exceeds
the aim, the predicted sections are held to the even grid measured instead.
:data:`PREDICTED_SECTIONS` off: the even multiple first, then sections chosen from it.

The search measures as little as decides: a multiple over budget is refuted on the vertices worst at
the first multiple measured, at the two key intervals where they are worst (:func:`witness_over`),
then at every interval (:func:`proven_over`); max and p99 are measured on the vertices whose bounds
may reach them (:func:`_worst_by_bounds`; per block, :func:`_blocks_by_bounds`, each vertex in the
blocks it may decide alone); and a frame interval another grid of the clip had is formed once
(:mod:`bonevat.stages.intervals`). Each decides what the
measure of every vertex at every interval decides (tests/test_bake_shortcuts.py).

Intervals in which a STEP channel jumps are left out of the measure (:func:`step_intervals`): no
rate blends a jump away, so they would only buy frames for nothing; verify still reports them.

The error measured is the interpolation alone: at each midpoint, the mode's blend of the two
frames' texels against the mode's texels of the rig's pose at that instant, each bone's decoded
transform applied to the vertices it moves with their four strongest unrounded weights. What the
mode cannot hold at all (shear in ``lbs``), weight rounding and texture precision are measured by
the later stages and by ``bonevat verify``, which reports the whole chain at the midpoints.

``--fps N`` forces one rate on every clip (:func:`forced_grids`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from fractions import Fraction

import numpy as np

from bonevat.accuracy import VertexSet, diagonals, mesh_offsets
from bonevat.anim.rigid import RigidPose, rigid_parts
from bonevat.anim.transforms import quat_to_matrix
from bonevat.baked import BakeOptions
from bonevat.decode import blend, bone_affines
from bonevat.encode.bones import ENCODERS
from bonevat.jit import use_kernels
from bonevat.kernels.midpoints import LINEAR_MODES
from bonevat.kernels.midpoints import interval_diffs as compiled_diffs
from bonevat.keyrate import KEY_GRID_SLACK, key_grid
from bonevat.model import Clip
from bonevat.rig import Character
from bonevat.sample import (
    KEYED_FRAMES_FACTOR,
    MAX_CLIP_FRAMES,
    RIGID_MIN_BONE_FRAMES,
    FrameGrid,
    frame_grid,
    rest_deltas,
    sample_deltas,
    sample_pose,
    sectioned_grid,
)
from bonevat.stages import intervals
from bonevat.stages.sections import choose_sections, predicted_sections

#: The base rate of a clip without an even key rate (:func:`key_rate`).
UNEVEN_BASE_RATE = Fraction(30)
#: The frame budget: the frames of every clip at this many per second (a source keyed faster
#: keeps its key rate), four times a 60 Hz display's, ten frames per key of a 24 fps source.
MAX_RATE = Fraction(240)
#: A clip may use up to this many frames per second of the budget its slower neighbours leave.
MAX_CLIP_RATE = Fraction(960)
#: Midpoint errors are computed for this many vertex × frame × coordinate values at a time.
CHUNK_VALUES = 1 << 22
#: The rate search measures a multiple's every vertex only where it may be within budget: first the
#: vertices worst at the first multiple measured, this share of each mesh's (at least
#: MIN_SUSPECTS), which settle most multiples below the chosen one (:func:`proven_over`).
SUSPECT_SHARE = 0.03
MIN_SUSPECTS = 64
#: Relative margin of a proof by suspects over the limits (float64 rounding, see proven_over).
PROOF_SLACK = 1.0e-9
#: A mesh's midpoint max and p99 are measured on the vertices whose bound may reach them, first
#: this share of each mesh, then the next, before every vertex (:func:`_worst_by_bounds`), in
#: characters of at least this many vertices (bench_bake.py's library of 1,500 vertices: its bounds
#: settle 140 of 142 measures, and its rate search takes a fifth less time).
BOUNDED_SHARES = (0.06, 0.25)
BOUNDED_MIN_VERTICES = 1024


@dataclass(frozen=True)
class ClipGrid:
    """Where one clip is sampled and why at that rate.

    how : "forced" (``--fps``), "keys" (a multiple of the source's even key rate), "sections" (runs
    of key intervals at their own multiples: ``grid.sections``; multiple is the largest) or "uneven" (no
    even key rate, see :func:`key_rate`: a multiple of :data:`UNEVEN_BASE_RATE`); base_rate : the rate the
    multiple multiplies (the key rate for "keys"); multiple : the grid's frames per base interval;
    capped : the midpoint budget asked for more than the cap allows; midpoint : {"max", "p99"} of
    the interpolation error at the chosen rate, the worst mesh's relative to its diagonal, and
    "mesh" naming it (None when not measured); reason : the choice in words.
    """

    grid: FrameGrid
    how: str
    base_rate: float | None = None
    multiple: int = 1
    capped: bool = False
    midpoint: dict | None = field(default=None)
    reason: str = ""
    #: the even grid a sectioned one replaces (bakes that extract root motion keep even frames), or
    #: the search that finds it when first asked (:attr:`uniform`)
    even: ClipGrid | Callable[[], ClipGrid] | None = field(default=None, compare=False, repr=False)

    @property
    def uniform(self) -> ClipGrid | None:
        """The even grid a sectioned one replaces, searched for where it was not needed before."""
        if callable(self.even):
            object.__setattr__(self, "even", self.even())
        return self.even


def forced_grids(clips: list[Clip], fps: float) -> list[ClipGrid]:
    """Every clip at ``fps``."""
    return [ClipGrid(frame_grid(c, fps), "forced", reason=f"--fps {fps:g}") for c in clips]


def key_rate(clip: Clip) -> Fraction | None:
    """Keys per second, exact, when every key of every channel lies on one even grid from the
    clip's start (:func:`bonevat.keyrate.key_grid`), else None."""
    grid = key_grid(clip)
    return None if grid is None else grid.rate


def measured_grids(
    options: BakeOptions, character: Character, clips: list[Clip], probe: VertexSet, sections: bool = True
) -> list[ClipGrid]:
    """Each clip's grid at the smallest multiple of its base rate whose midpoint error is within
    budget (see the module's docstring). probe : every vertex with its rig weights; sections : False
    where the bake is known to extract root motion (:mod:`bonevat.stages.rootplan`): even grids only,
    as under ``--root-motion extract``."""
    meshes = len(character.meshes)
    sizes = (diagonals(probe, rest_deltas(character), meshes), mesh_offsets(probe, meshes))
    names = [m.name for m in character.meshes]
    try:
        return _measured(options, character, clips, probe, sizes, names, sections)
    finally:
        forget_diffs()


def _measured(options, character, clips, probe, sizes, names, sections) -> list[ClipGrid]:
    grids = [_choose(options, character, clip, probe, sizes, names, sections) for clip in clips]
    fitted = fit_budget(grids, clips)
    tol = options.tolerances
    for i, (g, f) in enumerate(zip(grids, fitted, strict=True)):
        if f is not g:  # lowered: measure what the budget's rate leaves between frames
            per_mesh = midpoint_error(options.mode, character, clips[i], f.grid.rate, probe, sizes, names)
            worst = max(
                per_mesh,
                key=lambda r: max(r["max"] / tol.interpolation_rel, r["p99"] / tol.interpolation_p99_rel),
                default={"max": 0.0, "p99": 0.0, "mesh": ""},
            )
            fit = f"midpoint max {worst['max']:.2e}, p99 {worst['p99']:.2e} of '{worst['mesh']}'"
            fitted[i] = ClipGrid(f.grid, f.how, f.base_rate, f.multiple, True, worst, f"{f.reason}: {fit}")
    return fitted


def frame_budget(clips: list[Clip], base_rates: list[Fraction | None]) -> int:
    """The frames :data:`MAX_RATE` gives every clip (at its key rate where that is faster)."""
    return sum(
        frame_grid(c, float(max(MAX_RATE, b or 0))).count if c.duration > 0 else 1
        for c, b in zip(clips, base_rates, strict=True)
    )


def fit_budget(grids: list[ClipGrid], clips: list[Clip]) -> list[ClipGrid]:
    """The chosen grids, or, over the frame budget (:func:`frame_budget`), the fastest clips'
    multiples lowered one step at a time until it holds; each lowered clip's reason says so."""
    budget = frame_budget(clips, [g.base_rate if g.how == "keys" else None for g in grids])
    out = list(grids)
    total = sum(g.grid.count for g in out)
    while total > budget:
        # clips in sections have their frames where their motion needs them already
        lowerable = [k for k in range(len(out)) if out[k].multiple > 1 and _even(out[k].grid)]
        if not lowerable:
            break
        i = max(lowerable, key=lambda k: out[k].grid.rate)
        g = out[i]
        m = g.multiple - 1
        if g.grid.sectioned:  # even frames with STEP jumps held: the same, a frame per key fewer
            grid = sectioned_grid(clips[i], g.grid.key_rate, key_grid(clips[i]).intervals, [(0, m)])
        else:
            grid = frame_grid(clips[i], float(g.base_rate * m))
        total += grid.count - g.grid.count
        why = (
            f"capped at ×{m} ({grid.rate:g} fps) by the frame budget ({budget:,} frames, {MAX_RATE}/s a clip)"
        )
        out[i] = ClipGrid(grid, g.how, g.base_rate, m, True, None, f"{why}, ×{grids[i].multiple} chosen")
    return out


def _even(grid: FrameGrid) -> bool:
    """Evenly spaced frames (a STEP jump's held pair aside): one multiple in every section."""
    return not grid.sectioned or len({m for _, _, m in grid.sections}) == 1


def _choose(options, character, clip, probe, sizes, names, sections: bool = True) -> ClipGrid:
    keys = key_rate(clip)
    base = keys if keys is not None else UNEVEN_BASE_RATE
    how = "keys" if keys is not None else "uneven"
    if clip.duration <= 0.0:
        return ClipGrid(frame_grid(clip, base), how, base, 1, False, None, "a single pose")
    cap = max(1, min(math.floor(max(MAX_CLIP_RATE, base) / base), _frame_cap(clip, base)))
    tol = options.tolerances
    limits = (tol.interpolation_rel, tol.interpolation_p99_rel)
    tried: dict[int, tuple[float, dict | None]] = {}
    suspects: list[np.ndarray] = []  # the vertices worst at the first multiple measured

    def over(m: int, exact: bool = False) -> float:
        """How far over budget the worst mesh's midpoints are at multiple m (≤ 1: within); inf
        where the suspects alone prove it over (:func:`proven_over`), unless ``exact``."""
        if m in tried and (tried[m][1] is not None or not exact):
            return tried[m][0]
        fps = float(base * m)
        if suspects and not exact and keys is not None and WITNESS_KEYS:
            measured = max(k for k, v in tried.items() if v[1] is not None)
            if witness_over(
                options.mode, character, clip, (base, measured, m), probe, sizes, limits, suspects[0]
            ):
                tried[m] = (math.inf, None)
                return math.inf
        if (
            suspects
            and not exact
            and proven_over(options.mode, character, clip, fps, probe, sizes, limits, suspects[0])
        ):
            tried[m] = (math.inf, None)
            return math.inf
        per_mesh, rel = _midpoint_error(options.mode, character, clip, fps, probe, sizes, names)
        if not suspects and options.mode != "vertex":  # a vertex bake measures every vertex at once
            suspects.append(suspect_vertices(rel, sizes[1]))
        tried[m] = _worst(per_mesh, limits)
        return tried[m][0]

    m = 1
    allowed = options.mode != "vertex" and options.root_motion != "extract" and sections
    predicted = over(1) > 1.0 and keys is not None and allowed and PREDICTED_SECTIONS
    aim = min(cap, max(2, math.ceil(math.sqrt(over(1)))))
    if predicted:
        found = _predicted(options, character, clip, probe, sizes, names, cap, aim, limits)
        if found is not None:
            return replace(found, even=lambda: _even_later(options, character, clip, probe, sizes, names))
    if over(1) > 1.0:
        # interpolation error falls as the square of the frame interval: aim there, then step
        m = min(cap, max(2, math.ceil(math.sqrt(over(1)))))
        while over(m) > 1.0 and m < cap:
            m += 1
        while m > 2 and m - 1 not in tried and over(m - 1) <= 1.0:  # the aim overshot
            m -= 1
    capped = over(m, exact=True) > 1.0
    figures = tried[m][1]
    grid = frame_grid(clip, float(base * m))
    sectioned = None
    if (
        keys is not None
        and not capped
        and m > 1
        and options.mode != "vertex"
        and options.root_motion != "extract"
        and sections
    ):
        if not predicted:
            sectioned = _sections(options, character, clip, probe, sizes, names, m, limits)
        elif m > aim:  # the even grid measured larger than the aim the prediction was held to
            sectioned = _predicted(options, character, clip, probe, sizes, names, cap, m, limits)
    named = rate_text(base)
    what = f"keys at {named}/s" if keys is not None else f"no even key rate, base {named}/s"
    fit = f"midpoint max {figures['max']:.2e}, p99 {figures['p99']:.2e} of '{figures['mesh']}'"
    if capped:
        reason = f"{what}, capped at ×{m} ({grid.rate:g} fps): {fit}, over budget"
    elif m == 1:
        reason = f"{what}, ×1: {fit}"
    else:
        reason = f"{what}, ×{m}: {fit}; ×{m - 1} is over budget"
    even = ClipGrid(grid, how, base, m, capped, figures, reason)
    if sectioned is None and keys is not None and allowed:
        sectioned = _held(options, character, clip, probe, sizes, names, even, limits)
    return even if sectioned is None else replace(sectioned, even=even)


def _held(options, character, clip, probe, sizes, names, even: ClipGrid, limits) -> ClipGrid | None:
    """The even grid of ``even`` with its STEP jumps held by frame pairs (a section starting at each,
    :func:`bonevat.sample.sectioned_grid`), measured again; None where the clip has none."""
    kg = key_grid(clip)
    grid = sectioned_grid(clip, kg.rate, kg.intervals, [(0, even.multiple)])
    if not grid.held:
        return None
    ratio, figures = _worst(midpoint_error(options.mode, character, clip, grid, probe, sizes, names), limits)
    fit = f"midpoint max {figures['max']:.2e}, p99 {figures['p99']:.2e} of '{figures['mesh']}'"
    reason = f"{even.reason}; {len(grid.held)} STEP jumps held by a frame each: {fit}"
    capped = even.capped or ratio > 1.0
    return ClipGrid(grid, "sections", even.base_rate, even.multiple, capped, figures, reason)


def _worst(per_mesh, limits) -> tuple[float, dict]:
    return max(
        ((max(f["max"] / limits[0], f["p99"] / limits[1]), f) for f in per_mesh),
        key=lambda rf: rf[0],
        default=(0.0, {"max": 0.0, "p99": 0.0, "mesh": ""}),
    )


def _sections(options, character, clip, probe, sizes, names, m, limits) -> ClipGrid | None:
    """The clip in sections (:mod:`bonevat.stages.sections`) where they save frames over the even
    multiple m, within budget; else None."""

    def blocks(grid, starts):
        return block_shares(options.mode, character, clip, grid, starts, probe, sizes, limits)

    even = frame_grid(clip, float(clip_base(clip) * m)).count
    choose = lambda measure: choose_sections(clip, m, blocks, measure)  # noqa: E731
    return _sectioned(options, character, clip, probe, sizes, names, limits, m, even, choose)


def _sectioned(options, character, clip, probe, sizes, names, limits, m, even, choose) -> ClipGrid | None:
    """The clip in the sections ``choose(measure)`` finds (measure(grid) → the grid's share of the
    budget, measured), its reason naming the even grid at multiple m of ``even`` frames; None where
    it finds none."""
    found: dict[int, dict] = {}

    def measure(grid):
        ratio, worst = _worst(
            midpoint_error(options.mode, character, clip, grid, probe, sizes, names), limits
        )
        found[id(grid)] = worst
        return ratio

    grid = choose(measure)
    if grid is None:
        return None
    figures = found[id(grid)]
    base = grid.key_rate
    runs = ", ".join(f"×{mm} from key {k}" for k, _, mm in grid.sections)
    fit = f"midpoint max {figures['max']:.2e}, p99 {figures['p99']:.2e} of '{figures['mesh']}'"
    reason = (
        f"keys at {rate_text(base)}/s, {len(grid.sections)} sections ({runs}): {grid.count} frames "
        f"where ×{m} evenly takes {even}; {fit}"
    )
    top = max(mm for _, _, mm in grid.sections)
    return ClipGrid(grid, "sections", base, top, False, figures, reason)


#: A clip over budget at one frame per key takes sections predicted from the key grid's own blocks
#: (:func:`bonevat.stages.sections.predicted_sections`) where they save frames, without searching the
#: even multiple first (off: the even multiple's ladder, then sections chosen from it).
PREDICTED_SECTIONS = True


def _predicted(options, character, clip, probe, sizes, names, cap, aim, limits) -> ClipGrid | None:
    """The clip in sections predicted from its key grid (at most ``cap`` frames per key), measured
    within budget, where they save frames over the even grid at ``aim`` (the square law's multiple
    from one frame per key, or the even multiple the search measured within budget); else None.
    The reason names the even grid at ``aim`` by its frames alone."""

    def blocks(grid, starts):
        # every vertex measured: the prediction reads each vertex's error in every block
        return block_errors(options.mode, character, clip, grid, starts, probe, sizes, limits, True)

    even = frame_grid(clip, float(clip_base(clip) * aim)).count
    choose = lambda measure: predicted_sections(clip, cap, even, blocks, measure)  # noqa: E731
    return _sectioned(options, character, clip, probe, sizes, names, limits, aim, even, choose)


def clip_base(clip: Clip) -> Fraction:
    """The rate a clip's multiples multiply: its key rate, else :data:`UNEVEN_BASE_RATE`."""
    keys = key_rate(clip)
    return keys if keys is not None else UNEVEN_BASE_RATE


def _even_later(options, character, clip, probe, sizes, names) -> ClipGrid:
    """The clip's even grid, searched when a bake first asks for it (its differences then dropped)."""
    try:
        return _choose(options, character, clip, probe, sizes, names, sections=False)
    finally:
        forget_diffs()


def fit_texture(grids: list[ClipGrid], clips: list[Clip], fits) -> list[ClipGrid]:
    """The chosen grids, or, where their frames do not fit the texture (``fits(frames)`` False),
    the largest multiples lowered one step at a time until they do; each lowered clip is marked
    capped, its reason saying so. Unchanged when the base rates alone do not fit either (the plan
    then refuses the bake as before)."""
    grids = list(grids)
    total = lambda: sum(g.grid.count for g in grids)  # noqa: E731
    while not fits(total()):
        i = max(range(len(grids)), key=lambda k: grids[k].multiple)
        g = grids[i]
        if g.multiple <= 1:
            return grids
        m = g.multiple - 1
        if g.grid.sectioned:  # every run one frame per key fewer (at least one)
            runs = [(k, max(1, mm - 1)) for k, _, mm in g.grid.sections]
            grid = sectioned_grid(clips[i], g.grid.key_rate, key_grid(clips[i]).intervals, runs)
            reason = f"sections at one frame per key fewer to fit the texture (--max-size), largest ×{m}"
        else:
            grid = frame_grid(clips[i], float(g.base_rate * m))
            reason = f"×{m} ({grid.rate:g} fps) to fit the texture (--max-size), chosen ×{g.multiple}"
        how = g.how if grid.sectioned or g.how != "sections" else "keys"
        grids[i] = ClipGrid(grid, how, g.base_rate, m, True, None, reason)
    return grids


def rate_text(rate: Fraction) -> str:
    """A rate in words: ``24``, ``75/2 = 37.5``, ``30000/1001 = 29.97``."""
    if rate.denominator == 1:
        return str(rate.numerator)
    return f"{rate.numerator}/{rate.denominator} = {float(rate):.6g}"


def _frame_cap(clip: Clip, base: Fraction) -> int:
    """The largest multiple of ``base`` whose grid :func:`bonevat.sample.frame_grid` still allows
    for ``clip`` (at least 1: the base rate's own grid is checked, and refused, there)."""
    keys = max((len(c.times) for c in clip.channels), default=0)
    limit = max(MAX_CLIP_FRAMES, KEYED_FRAMES_FACTOR * keys)
    return max(1, math.floor((limit - 1) / max(clip.duration * float(base), 1e-300)))


def midpoint_error(mode: str, character: Character, clip: Clip, fps, probe: VertexSet, sizes, names):
    """[{"mesh", "max", "p99"}] per mesh: the interpolation error halfway between the frames of
    ``clip`` at ``fps`` (or on a :class:`~bonevat.sample.FrameGrid`), per vertex its worst over the
    midpoints, relative to the mesh's diagonal. sizes : (diagonals (M,), offsets (M + 1,))."""
    return _midpoint_error(mode, character, clip, fps, probe, sizes, names)[0]


def _midpoint_error(mode, character, clip, fps, probe, sizes, names):
    """:func:`midpoint_error` and (V,) each vertex's worst relative to its mesh's diagonal."""
    grid = fps if isinstance(fps, FrameGrid) else frame_grid(clip, fps)
    diag, offsets = sizes
    times = midpoint_times(grid)
    worst = None
    if mode != "vertex" and len(probe.positions) >= BOUNDED_MIN_VERTICES:
        worst = _worst_by_bounds(mode, character, clip, times, probe, grid.held, offsets)
    if worst is None:
        worst = _worst_per_vertex(mode, character, clip, times, probe, held=grid.held)
    out, rels = [], []
    for k, name in enumerate(names):
        rel = worst[offsets[k] : offsets[k + 1]] / max(float(diag[k]), 1e-30)
        rels.append(rel)
        if len(rel):
            out.append({"mesh": name, "max": float(rel.max()), "p99": float(np.percentile(rel, 99))})
    return out, np.concatenate(rels) if rels else np.zeros(0)


#: :func:`_worst_by_bounds` measures at a larger share only the vertices the smaller one did not
#: (True: all again; a vertex's measure is its own, so the values are the same).
REMEASURE_SHARES = False


def _worst_by_bounds(mode, character, clip, times, probe: VertexSet, held, offsets) -> np.ndarray | None:
    """(V,) per vertex its worst midpoint error where it decides a mesh's max or p99, elsewhere an
    upper bound below those, or None where the bounds do not settle it (then every vertex is
    measured). Compiled path only: there a vertex's measure is its own, whichever vertices share the
    call, so the values that decide are the ones a measure of every vertex finds, bit for bit.

    Bound: at a midpoint f, |Σ_i w_i ΔM_i(f) (x, 1)| ≤ Σ_i w_i (‖ΔA_i(f)‖_F |x − p_i| + |ΔM_i(f) (p_i, 1)|),
    ΔA_i the 3×3 part and p_i bone i's pivot; over the midpoints, U = Σ_i w_i (α_i |x − p_i| + β_i)
    with α_i, β_i each term's largest. Per mesh of n vertices, np.percentile(·, 99) reads only the
    c = n − floor(0.99 (n − 1)) largest values: the vertices with the largest U are measured
    (:data:`BOUNDED_SHARES` of the mesh in turn), and where every other vertex's U lies below the c-th
    largest measured error, those c values are the mesh's c largest."""
    v = len(probe.positions)
    keep = ~step_intervals(clip, times[0::2], held)
    if len(times) < 3 or not keep.any():
        return None
    diff = _interval_diffs(mode, character, clip, times, keep, True)
    if not use_kernels(v * len(diff)):
        return None
    from bonevat.kernels.midpoints import bone_bounds
    from bonevat.kernels.skin import linear_skin_norms as compiled

    pivots = character.skeleton.pivots
    alpha, beta = bone_bounds(diff, pivots)  # (B,) each
    reach = np.linalg.norm(probe.positions[:, None, :] - pivots[probe.bones], axis=-1)  # (V, 4)
    bound = np.einsum("vk,vk->v", probe.weights, alpha[probe.bones] * reach + beta[probe.bones])
    bound *= 1.0 + PROOF_SLACK
    measured = np.empty(v)
    done = np.zeros(v, dtype=bool)  # measured at an earlier share: the same values again
    for share in BOUNDED_SHARES:
        chosen, needs = [], []
        for k in range(len(offsets) - 1):
            a, b = int(offsets[k]), int(offsets[k + 1])
            n = b - a
            if not n:
                continue
            c = n - math.floor(0.99 * (n - 1))
            take = min(n, max(2 * c, MIN_SUSPECTS, math.ceil(share * n)))
            top = a + np.argpartition(bound[a:b], n - take)[n - take :]
            chosen.append(top)
            needs.append((a, b, c, top))
        sel = np.sort(np.concatenate(chosen))
        new = sel if REMEASURE_SHARES else sel[~done[sel]]
        if len(new):
            measured[new] = compiled(probe.positions[new], probe.bones[new], probe.weights[new], diff)
            done[new] = True
        worst = bound.copy()
        worst[sel] = measured[sel]
        settled = True
        for a, b, c, top in needs:
            if len(top) == b - a:
                continue
            inside = np.zeros(b - a, dtype=bool)
            inside[top - a] = True
            cth = np.partition(worst[top], len(top) - c)[len(top) - c]  # the c-th largest measured
            if not bound[a:b][~inside].max() < cth:
                settled = False
                break
        if settled:
            return worst
    return None


def suspect_vertices(rel: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Sorted indices of each mesh's :data:`SUSPECT_SHARE` (at least :data:`MIN_SUSPECTS`) vertices
    largest in ``rel`` (V,), offsets (M + 1,) each mesh's first vertex."""
    out = []
    for k in range(len(offsets) - 1):
        a, b = int(offsets[k]), int(offsets[k + 1])
        n = b - a
        take = min(n, max(MIN_SUSPECTS, math.ceil(SUSPECT_SHARE * n)))
        if take:
            out.append(a + np.argpartition(rel[a:b], n - take)[n - take :])
    return np.sort(np.concatenate(out)) if out else np.zeros(0, dtype=np.int64)


def proven_over(mode, character, clip, fps, probe: VertexSet, sizes, limits, suspects) -> bool:
    """True when the vertices ``suspects`` alone prove the midpoint error at ``fps`` over budget for
    some mesh: one of them over the max's limit, or more of them over the p99's limit than the
    percentile leaves above it. A vertex's error depends on its own influences only, so the
    suspects' errors are those a measure of every vertex finds (to the float64 rounding of another
    product where the vertex count moves a product between paths: :data:`PROOF_SLACK` covers it),
    and the max and p99 of every vertex are at least as large; False says nothing."""
    sub = VertexSet(
        probe.positions[suspects],
        probe.bones[suspects],
        probe.weights[suspects],
        probe.mesh_of_vertex[suspects],
    )
    worst = _worst_per_vertex(mode, character, clip, midpoint_times(frame_grid(clip, fps)), sub)
    mesh = np.searchsorted(sizes[1], suspects, side="right") - 1
    return _proves_over(worst, mesh, sizes, limits)


#: A multiple is first refuted on the suspects at this many key intervals, those where they are worst
#: at the largest multiple measured (:func:`witness_over`); 0: at every interval (:func:`proven_over`).
WITNESS_KEYS = 2


def witness_over(mode, character, clip, multiples, probe: VertexSet, sizes, limits, suspects) -> bool:
    """True when the suspects prove the midpoint error at multiple m of the key rate over budget, as
    :func:`proven_over` does, from the frame intervals of :data:`WITNESS_KEYS` key intervals alone:
    those where the suspects are worst at the multiple ``measured``. multiples : (key rate,
    measured, m). The intervals are sampled as a run of the grid's own times, so their differences
    are the grid's (:mod:`bonevat.stages.intervals`; to float64 rounding where the run's size takes
    another path than the whole grid's, which :data:`PROOF_SLACK` covers), and a vertex's worst over
    some intervals is at most its worst over all; False says nothing."""
    base, measured, m = multiples
    kg = key_grid(clip)
    grid, seen = frame_grid(clip, float(base * m)), frame_grid(clip, float(base * measured))
    if grid.count != kg.intervals * m + 1 or seen.count != kg.intervals * measured + 1:
        return False
    sub = VertexSet(
        probe.positions[suspects],
        probe.bones[suspects],
        probe.weights[suspects],
        probe.mesh_of_vertex[suspects],
    )
    starts = np.arange(0, kg.intervals * measured, measured)
    at_keys = _worst_per_vertex(mode, character, clip, midpoint_times(seen), sub, starts)  # (S, K)
    diag, offsets = sizes
    mesh = np.searchsorted(offsets, suspects, side="right") - 1
    score = np.zeros(kg.intervals)
    for k in range(len(diag)):
        rel = at_keys[mesh == k] / max(float(diag[k]), 1e-30)
        if not len(rel):
            continue
        score = np.maximum(score, rel.max(axis=0) / limits[0])
        n = int(offsets[k + 1] - offsets[k])
        c = n - math.floor(0.99 * (n - 1))
        if c <= len(rel):
            score = np.maximum(score, np.sort(rel, axis=0)[len(rel) - c] / limits[1])
    chosen = np.sort(np.argsort(-score, kind="stable")[:WITNESS_KEYS])
    times = midpoint_times(grid)
    keep = ~step_intervals(clip, times[0::2], grid.held)
    worst = np.zeros(len(suspects))
    runs = []
    first = 0
    while first < len(chosen):  # runs of adjacent key intervals
        last = first
        while last + 1 < len(chosen) and chosen[last + 1] == chosen[last] + 1:
            last += 1
        i0, i1 = int(chosen[first]) * m, (int(chosen[last]) + 1) * m  # the grid's intervals [i0, i1)
        first = last + 1
        if keep[i0:i1].any():
            runs.append((i0, i1))
    if runs and intervals.SHARED and JOINED_RUNS:
        diff = _joined_run_diffs(mode, character, clip, times, keep, runs)
        np.maximum(worst, _skin_norms(sub, diff), out=worst)
    else:
        for i0, i1 in runs:
            diff = _run_diffs(mode, character, clip, times[2 * i0 : 2 * i1 + 1], keep[i0:i1], len(times))
            np.maximum(worst, _skin_norms(sub, diff), out=worst)
    return _proves_over(worst, mesh, sizes, limits)


#: :func:`witness_over` asks the interval store for its runs of intervals in one call, so that they
#: are sampled in one (off: a call per run; a vertex's worst over all runs is the same maximum).
JOINED_RUNS = True


def _joined_run_diffs(mode, character, clip, times, keep, runs) -> np.ndarray:
    """(I, B, 3, 4) the ``keep`` intervals' differences of the grid intervals ``runs`` [(i0, i1)] of
    ``times``, asked of the store as one call: the runs' own times, each next run's first time once
    more between them (an interval of no use, dropped, as :func:`bonevat.stages.intervals._runs`
    joins the runs it samples), each run formed as the grid's."""
    pieces, columns, at = [], [], 0
    for i0, i1 in runs:
        if pieces:
            pieces.append(times[2 * i0 : 2 * i0 + 1])
            at += 1
        pieces.append(times[2 * i0 : 2 * i1 + 1])
        columns.append(at + np.flatnonzero(keep[i0:i1]))
        at += i1 - i0
    table = _store(clip, mode).diffs(
        np.concatenate(pieces),
        lambda t: _formed_every(mode, character, clip, t),
        lambda n: _sampling_paths(character.skeleton.count, n),
        len(times),
    )
    return np.ascontiguousarray(table[..., np.concatenate(columns)]).transpose(3, 0, 1, 2)


def _run_diffs(mode, character, clip, times, keep, whole: int) -> np.ndarray:
    """(I, B, 3, 4) the ``keep`` intervals' differences of ``times``, a run of a grid of ``whole``
    times, formed as the grid's (and kept for it: :mod:`bonevat.stages.intervals`)."""
    if not intervals.SHARED:
        return _formed(mode, character, clip, times, keep, True)[0]
    table = _store(clip, mode).diffs(
        times,
        lambda t: _formed_every(mode, character, clip, t),
        lambda n: _sampling_paths(character.skeleton.count, n),
        whole,
    )
    return np.ascontiguousarray(table[..., keep]).transpose(3, 0, 1, 2)


def _skin_norms(vs: VertexSet, diff: np.ndarray) -> np.ndarray:
    """(V,) each vertex's largest skinned difference over the intervals of ``diff``."""
    if use_kernels(len(vs.positions) * len(diff)):
        from bonevat.kernels.skin import linear_skin_norms as compiled

        return compiled(vs.positions, vs.bones, vs.weights, diff)
    return linear_skin_norms(vs, diff)


def _proves_over(worst: np.ndarray, mesh: np.ndarray, sizes, limits) -> bool:
    """Whether the suspects' worst errors ``worst`` (of the vertices of meshes ``mesh``) put some mesh
    over budget: one over the max's limit, or more over the p99's than the percentile leaves above it."""
    diag, offsets = sizes
    for k in range(len(diag)):
        n = int(offsets[k + 1] - offsets[k])
        rel = worst[mesh == k] / max(float(diag[k]), 1e-30)
        if not n or not len(rel):
            continue
        if rel.max() > limits[0] * (1.0 + PROOF_SLACK):
            return True
        # np.percentile(·, 99) interpolates from the sorted value at floor(0.99 (n − 1)) up: it is
        # over the limit when every value from there on is
        if np.count_nonzero(rel > limits[1] * (1.0 + PROOF_SLACK)) >= n - math.floor(0.99 * (n - 1)):
            return True
    return False


def block_shares(mode, character, clip, grid: FrameGrid, starts, probe, sizes, limits) -> np.ndarray:
    """(blocks,) per block of key intervals from ``starts`` (a grid of sections), the largest share
    of the budget (max or p99 of a mesh's vertices, each its worst over the block's midpoints)."""
    return block_errors(mode, character, clip, grid, starts, probe, sizes, limits).share


def block_errors(
    mode, character, clip, grid: FrameGrid, starts, probe, sizes, limits, exact: bool = False
) -> BlockErrors:
    """Each vertex's worst midpoint error per block of key intervals from ``starts`` (a grid of
    sections), relative to its mesh's diagonal (:class:`BlockErrors`); exact : every vertex measured
    in every block (else bounds where they cannot decide the block's max or p99)."""
    groups = grid.frame_at_key(np.asarray(starts))
    diag, offsets = sizes
    times = midpoint_times(grid)
    worst = None
    bounded = BOUNDED_BLOCKS and not exact
    if bounded and mode != "vertex" and len(probe.positions) >= BOUNDED_MIN_VERTICES:
        worst = _blocks_by_bounds(mode, character, clip, times, probe, groups, grid.held, offsets)
    if worst is None:
        worst = _worst_per_vertex(mode, character, clip, times, probe, groups, grid.held)  # (V, G)
    rel = np.empty_like(worst)
    for k in range(len(diag)):
        rel[offsets[k] : offsets[k + 1]] = worst[offsets[k] : offsets[k + 1]] / max(float(diag[k]), 1e-30)
    return BlockErrors(rel, np.asarray(offsets), limits)


@dataclass(frozen=True)
class BlockErrors:
    """rel : (V, G) each vertex's worst midpoint error in each block relative to its mesh's diagonal
    (measured, or where a vertex cannot decide a block's max or p99 an upper bound: see
    :func:`block_errors`);
    offsets : (M + 1,) each mesh's first vertex; limits : (max, p99) of the budget."""

    rel: np.ndarray
    offsets: np.ndarray
    limits: tuple

    @property
    def share(self) -> np.ndarray:
        """(G,) per block the largest share of the budget (max or p99 of a mesh's vertices)."""
        share = np.zeros(self.rel.shape[1])
        for lo, hi in zip(self.offsets[:-1], self.offsets[1:], strict=True):
            rel = self.rel[lo:hi]
            if len(rel):
                share = np.maximum(share, rel.max(axis=0) / self.limits[0])
                share = np.maximum(share, np.percentile(rel, 99, axis=0) / self.limits[1])
        return share

    def scaled(self, factors: np.ndarray) -> tuple[float, np.ndarray]:
        """The whole grid's share of the budget were each block's errors ``factors`` (G,) times
        these (the square law: (frames per key measured / frames per key then)²), and the blocks
        that decide it: the block of the worst vertex of a mesh over the max's limit, the blocks
        of the vertices over the p99's limit among those a p99 over it reads (each vertex's worst
        block)."""
        rel = self.rel * factors
        block = rel.argmax(axis=1)
        worst = rel[np.arange(len(rel)), block]
        ratio, deciding = 0.0, np.zeros(rel.shape[1], dtype=bool)
        for lo, hi in zip(self.offsets[:-1], self.offsets[1:], strict=True):
            n = int(hi - lo)
            if not n:
                continue
            mesh = worst[lo:hi]
            top = float(mesh.max())
            p99 = float(percentile99(mesh))
            ratio = max(ratio, top / self.limits[0], p99 / self.limits[1])
            if top > self.limits[0]:
                deciding[block[lo + int(mesh.argmax())]] = True
            if p99 > self.limits[1]:
                c = n - math.floor(0.99 * (n - 1))
                top = lo + np.argpartition(mesh, n - c)[n - c :]
                deciding[block[top[worst[top] > self.limits[1]]]] = True
        return ratio, deciding


#: :func:`block_shares` measures each block's max and p99 on the vertices whose bound may reach them,
#: as :func:`_worst_by_bounds` measures a grid's (off: every vertex).
BOUNDED_BLOCKS = True
#: ... and measures every vertex at once where the bounds leave more than this share of the
#: (vertex, block) pairs to measure.
BLOCKS_MEASURED_SHARE = 0.6
#: ... each vertex in the blocks where its bound may reach the block's figures alone (off: in every
#: block, once it is measured in one).
BLOCKS_APART = True


def _blocks_by_bounds(
    mode, character, clip, times, probe: VertexSet, groups, held, offsets
) -> np.ndarray | None:
    """(V, G) per vertex its worst midpoint error over each run of frame intervals from ``groups``
    where it may decide a mesh's max or p99 in that run, elsewhere an upper bound below those; or
    None where the bounds leave too much to measure. :func:`_worst_by_bounds`' bound and argument,
    run by run: the bound's per-bone terms are the run's largest, the vertices with the largest
    bounds in a run are measured there, and a run is settled for a mesh where every vertex not
    measured there has a bound below the c-th largest error measured there (so the run's c largest
    errors, all that its max and p99 read, are measured ones; the other values do not matter)."""
    v = len(probe.positions)
    keep = ~step_intervals(clip, times[0::2], held)
    if len(times) < 3 or not keep.any():
        return None
    diff = _interval_diffs(mode, character, clip, times, keep, False)  # (I, B, 3, 4), zero where left out
    if not use_kernels(v * len(diff)):
        return None
    from bonevat.kernels.midpoints import run_bounds, vertex_bounds
    from bonevat.kernels.skin import linear_skin_norms, skin_norms_by_run

    pivots = character.skeleton.pivots
    alpha, beta = run_bounds(diff, pivots, groups)  # (G, B) each
    reach = np.linalg.norm(probe.positions[:, None, :] - pivots[probe.bones], axis=-1)  # (V, 4)
    bound = vertex_bounds(probe.weights, probe.bones, reach, alpha, beta)  # (V, G)
    bound *= 1.0 + PROOF_SLACK
    g = len(groups)
    wanted = np.zeros((v, g), dtype=bool)
    columns = np.arange(g)
    meshes = []
    for k in range(len(offsets) - 1):
        lo, hi = int(offsets[k]), int(offsets[k + 1])
        n = hi - lo
        if n:
            c = n - math.floor(0.99 * (n - 1))
            take = min(n, max(2 * c, MIN_SUSPECTS, math.ceil(BOUNDED_SHARES[0] * n)))
            top = np.argpartition(bound[lo:hi], n - take, axis=0)[n - take :]  # (take, G)
            wanted[lo + top, columns] = True
            meshes.append((lo, hi, c))
    if not BLOCKS_APART:
        wanted[:] = wanted.any(axis=1, keepdims=True)
    worst = bound.copy()
    done = np.zeros((v, g), dtype=bool)
    while True:  # measure, then every pair whose bound reaches a c-th largest measured there
        todo = wanted & ~done
        if wanted.sum() > BLOCKS_MEASURED_SHARE * v * g:
            return None
        rows = np.flatnonzero(todo.any(axis=1))
        if len(rows):
            sub = todo[rows]
            args = (probe.positions[rows], probe.bones[rows], probe.weights[rows], diff, groups)
            got = skin_norms_by_run(*args, sub) if BLOCKS_APART else linear_skin_norms(*args)
            worst[rows] = np.where(sub, got, worst[rows])
            done |= todo
        more = np.zeros((v, g), dtype=bool)
        for lo, hi, c in meshes:
            inside = done[lo:hi]
            if inside.all():
                continue
            got = np.where(inside, worst[lo:hi], -np.inf)  # every run has at least c measured
            n = hi - lo
            cth = np.partition(got, n - c, axis=0)[n - c]  # (G,) the c-th largest measured
            more[lo:hi] = ~inside & (bound[lo:hi] >= cth)
        if not more.any():
            return worst
        wanted |= more


def percentile99(values: np.ndarray) -> float:
    """``np.percentile(values, 99)`` of a 1-D float64 array by one partition: numpy 1.26's linear
    method (virtual index (n − 1) · 0.99, its two neighbours' lerp as numpy's ``_lerp`` takes it),
    the same operations and so the same bits, a tenth of the time on a mesh's vertices; numpy's
    own where a value is NaN."""
    n = len(values)
    if not n or np.isnan(values).any():
        return float(np.percentile(values, 99))
    at = (n - 1) * (99 / 100)
    lo = math.floor(at)
    hi = min(lo + 1, n - 1)
    t = at - lo
    part = np.partition(values, [lo, hi] if hi != lo else lo)
    a, b = part[lo], part[hi]
    step = b - a
    return float(b - step * (1 - t) if t >= 0.5 else a + step * t)


def midpoint_times(grid: FrameGrid) -> np.ndarray:
    """(2F − 1,) the grid's frames at even indices, the midpoints between them at odd ones."""
    t = grid.times
    out = np.empty(max(2 * len(t) - 1, 1))
    out[0::2] = t
    out[1::2] = 0.5 * (t[:-1] + t[1:])
    return out


def _worst_per_vertex(
    mode: str, character: Character, clip: Clip, times: np.ndarray, probe: VertexSet, groups=None, held=()
):
    """(V,) each vertex's largest interpolation error over the midpoints of ``times`` (frames at
    even indices, midpoints at odd); (V, G) its largest over each run of frame intervals from
    ``groups`` (G first intervals) when given (bone modes). held : the frame pairs holding STEP
    jumps (:attr:`bonevat.sample.FrameGrid.held`)."""
    v = len(probe.positions)
    shape = (v,) if groups is None else (v, len(groups))
    if len(times) < 3 or not v:
        return np.zeros(shape)
    sk = character.skeleton
    keep = ~step_intervals(clip, times[0::2], held)
    if not keep.any():
        return np.zeros(shape)
    a, b, mid = slice(0, -1, 2), slice(2, None, 2), slice(1, None, 2)
    if mode == "vertex":
        from bonevat.bake import rig_vertices

        deltas = sample_deltas(character, clip, times)
        texels, _ = rig_vertices(character).encoder()(deltas, sk.pivots)
        blended = blend(mode, texels[a][keep], texels[b][keep], 0.5)[..., 0, :3]
        return np.linalg.norm(blended - texels[mid][keep][..., 0, :3], axis=-1).max(axis=0)
    diff = _interval_diffs(mode, character, clip, times, keep, groups is None)
    if use_kernels(v * len(diff)):
        from bonevat.kernels.skin import linear_skin_norms as compiled

        return compiled(probe.positions, probe.bones, probe.weights, diff, groups)
    return linear_skin_norms(probe, diff, groups)


#: The last few (clip, mode, times, kept intervals only, per-bone differences) the midpoint measure
#: formed: the rate search measures one grid's midpoints more than once (a multiple for the rate,
#: then its blocks for sections; a sectioned grid as a whole, then its blocks), and forming them
#: (sampling the hierarchy, encoding, decoding) costs more than skinning them.
_DIFFS: list[tuple] = []
DIFFS_KEPT = 2
#: An lbs bake's midpoint poses are sampled without their matrices (:func:`bonevat.sample.sample_pose`:
#: the encoder reads rotations, translations and scales alone, the same texels either way).
POSES_WITHOUT_MATRICES = True
#: The linear modes' differences are formed by :func:`bonevat.kernels.midpoints.interval_diffs` on the
#: compiled path (the same float64 operations as the numpy below, bone by bone).
COMPILED_DIFFS = True


def _interval_diffs(mode, character, clip, times, keep, kept_only: bool) -> np.ndarray:
    """(I, B, 3, 4) at each frame interval's midpoint the mode's blend of the two frames' transforms
    less its transform of the rig's pose there; only the ``keep`` intervals when ``kept_only``, else
    every interval with the others zero. Remembered for the next calls on the same times, and each
    interval's for the clip's next grids (:mod:`bonevat.stages.intervals`)."""
    kept_only = kept_only and not keep.all()  # the same differences either way
    key = (mode, times.tobytes(), keep.tobytes(), kept_only)
    for entry in _DIFFS:
        if entry[0] is clip and entry[1] == key:
            return entry[2]
    if intervals.SHARED:
        table = _store(clip, mode).diffs(
            times,
            lambda t: _formed_every(mode, character, clip, t),
            lambda n: _sampling_paths(character.skeleton.count, n),
        )  # (B, 3, 4, I)
        if kept_only:
            diff = np.ascontiguousarray(table[..., keep]).transpose(3, 0, 1, 2)
        elif keep.all():
            diff = table.transpose(3, 0, 1, 2)
        else:
            table = table.copy()
            table[..., ~keep] = 0.0
            diff = table.transpose(3, 0, 1, 2)
    else:
        diff = _formed(mode, character, clip, times, keep, kept_only)[0]
    _DIFFS.insert(0, (clip, key, diff))
    del _DIFFS[DIFFS_KEPT:]
    return diff


def _formed(mode, character, clip, times, keep, kept_only: bool) -> tuple[np.ndarray, bool]:
    """:func:`_interval_diffs` formed from a sampling of ``times``, and whether the rigid poser posed
    them."""
    sk = character.skeleton
    # only the texels are read: an lbs bake's poses are sampled without their matrices
    sample = sample_pose if mode == "lbs" and POSES_WITHOUT_MATRICES else sample_deltas
    pose = sample(character, clip, times)
    rigid = isinstance(pose, RigidPose) or rigid_parts(pose) is not None
    texels, _ = ENCODERS[mode](pose, sk.pivots)
    a, b, mid = slice(0, -1, 2), slice(2, None, 2), slice(1, None, 2)
    linear = mode in LINEAR_MODES and texels.dtype == np.float64
    if COMPILED_DIFFS and linear and use_kernels(len(keep) * sk.count):
        diff = compiled_diffs(mode, texels, sk.pivots, keep, kept_only)
    elif kept_only:
        blended = mode_affines(mode, blend(mode, texels[a][keep], texels[b][keep], 0.5), sk.pivots)
        diff = blended - mode_affines(mode, texels[mid][keep], sk.pivots)
    else:
        diff = mode_affines(mode, blend(mode, texels[a], texels[b], 0.5), sk.pivots)
        diff -= mode_affines(mode, texels[mid], sk.pivots)
        diff[~keep] = 0.0
    return diff, rigid


def _formed_every(mode, character, clip, times) -> tuple[np.ndarray, bool]:
    """(B, 3, 4, I) every interval's difference of ``times``, frames last, and whether the rigid
    poser posed them."""
    keep = np.ones((len(times) - 1) // 2, dtype=bool)
    diff, rigid = _formed(mode, character, clip, times, keep, False)
    return np.ascontiguousarray(diff.transpose(1, 2, 3, 0)), rigid


def _sampling_paths(bones: int, n: int) -> tuple[bool, bool, bool]:
    """The choices a sampling of n times and the forming of its differences make by their size: the
    rigid poser, the compiled poser and encoders, the compiled differences."""
    return (bones * n >= RIGID_MIN_BONE_FRAMES, use_kernels(bones * n), use_kernels(bones * ((n - 1) // 2)))


#: The interval store of the clip measured last (:mod:`bonevat.stages.intervals`).
_STORE: list = []


def _store(clip, mode: str):
    if not _STORE or _STORE[0].clip is not clip or _STORE[0].mode != mode:
        _STORE[:] = [intervals.IntervalStore(clip, mode)]
    return _STORE[0]


def forget_diffs() -> None:
    """Drop the remembered differences (:func:`measured_grids` does when it is done)."""
    _DIFFS.clear()
    _STORE.clear()


def step_intervals(clip: Clip, frames: np.ndarray, held=()) -> np.ndarray:
    """(F − 1,) True for the frame intervals in which a STEP channel jumps: its value changes at a
    key time inside the interval, or within a thousandth of an interval of either end. No rate
    blends a jump away (the midpoint stays half the jump off), so these intervals do not choose
    the rate; verify still measures them. Where a frame pair holds the jump (``held``: the first
    frame of each pair, :func:`bonevat.sample.sectioned_grid`), only the pair's own interval, which
    nothing plays, is left out: its neighbours blend no jump."""
    out = np.zeros(max(len(frames) - 1, 0), dtype=bool)
    if not len(out):
        return out
    pairs = np.zeros(len(out), dtype=bool)
    pairs[list(held)] = True
    spacing = np.diff(frames)[~pairs]
    slack = KEY_GRID_SLACK * float(np.min(spacing)) if len(spacing) else 0.0
    for ch in clip.channels:
        if ch.interpolation != "STEP" or len(ch.times) < 2:
            continue
        changes = np.any(ch.values[1:] != ch.values[:-1], axis=tuple(range(1, ch.values.ndim)))
        for t in ch.times[1:][changes]:
            near = (frames[:-1] <= t + slack) & (frames[1:] >= t - slack)
            out |= near & pairs if (near & pairs).any() else near
    return out


def mode_affines(mode: str, texels: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """(F, B, 3, 4) float64: each bone's transform as its texels decode, acting on (x, y, z, 1):
    :func:`bonevat.decode.bone_affines` for lbs and matrix; for dqs the rigid motion of each bone's
    unit dual quaternion alone (the per-vertex blend of several bones' dual quaternions is a rigid
    motion close to their linear blend, so this measures each bone's interpolation, not the blend's).
    """
    if mode != "dqs":
        return bone_affines(mode, texels, pivots)
    real, dual = texels[..., 0, :], texels[..., 1, :]
    norm = np.linalg.norm(real, axis=-1, keepdims=True)
    real, dual = real / norm, dual / norm
    rv, rw, dv, dw = real[..., :3], real[..., 3:], dual[..., :3], dual[..., 3:]
    out = np.zeros((*texels.shape[:-2], 3, 4))
    out[..., :3] = quat_to_matrix(real)
    out[..., 3] = 2.0 * (rw * dv - dw * rv + np.cross(rv, dv))
    return out


def linear_skin_norms(vs: VertexSet, delta: np.ndarray, groups=None) -> np.ndarray:
    """(V,) the largest |Σ_i w_i ΔM_{b_i}(f) (x, 1)| over the frames f of ``delta`` (F, B, 3, 4);
    (V, G) the largest over each run of frames from ``groups`` (G first frames) when given.

    Linear blend skinning is linear in the bones' transforms, so the difference of two skins is the
    skin of the transforms' difference: one product of each vertex's weights ⊗ (x, y, z, 1) row
    (V × 4B, four non-zero blocks) with the differences laid out (4B × 3F), dense, a block of
    vertices at a time.
    """
    f, b = delta.shape[:2]
    v = len(vs.positions)
    stacked = np.ascontiguousarray(delta.transpose(1, 3, 0, 2).reshape(b * 4, f * 3))  # (4B, 3F)
    homo = np.concatenate([vs.positions, np.ones((v, 1))], axis=1)
    out = np.zeros(v if groups is None else (v, len(groups)))
    block = max(1, CHUNK_VALUES // max(f * 3 + b * 4, 1))
    for v0 in range(0, v, block):
        sl = slice(v0, v0 + block)
        n = len(homo[sl])
        rows = np.zeros((n, b, 4))
        idx = np.arange(n)[:, None]
        np.add.at(rows, (idx, vs.bones[sl]), vs.weights[sl][..., None] * homo[sl][:, None, :])
        moved = (rows.reshape(n, b * 4) @ stacked).reshape(n, f, 3)
        norms = np.sqrt(np.einsum("vfi,vfi->vf", moved, moved))
        out[sl] = norms.max(axis=1) if groups is None else np.maximum.reduceat(norms, groups, axis=1)
    return out
