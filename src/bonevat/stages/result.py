"""Stage 9: the clips as the texture stores them, and the bake's result."""

from __future__ import annotations

from pathlib import Path

from bonevat.accuracy import lod_errors
from bonevat.baked import BakedClip, BakeOptions, BakeResult
from bonevat.encode.layout import FIRST_FRAME_ROW


def baked_clips(inputs, grids, skins, poses, measured, tol) -> list[BakedClip]:
    """Each clip's rows, rate, loop and bounds. A clip is closed (its last pose repeats its
    first) when the exact skins of its ends are within the loop-gap tolerance, or, extracting root
    motion, as its root curve was cut."""
    out = []
    row = FIRST_FRAME_ROW
    for i, (clip, grid, err) in enumerate(zip(inputs.clips, grids, measured.errors, strict=True)):
        frames = grid.grid.count
        closed = frames > 1 and err.loop_gap <= tol.loop_gap_rel * skins.scene_diagonal
        curve = poses.curves[i] if poses.root is not None else None
        if curve is not None:  # the curve's ramp was cut for this closedness: keep the two in step
            closed = curve.closed
        out.append(
            BakedClip(
                clip.name,
                row,
                frames,
                grid.grid.rate,
                float(grid.grid.span) if frames > 1 else clip.duration,
                clip.start,
                closed,
                err.bounds_min.min(axis=0),
                err.bounds_max.max(axis=0),
                list(zip(err.bounds_min, err.bounds_max, strict=True)),
                None if curve is None else curve.displacement,
                grid,
            )
        )
        row += frames
    return out


def bake_result(options: BakeOptions, inputs, grids, skins, poses, texels, measured, warnings) -> BakeResult:
    return BakeResult(
        name=options.name or Path(inputs.path).stem,
        options=options,
        character=inputs.character,
        layout=texels.layout,
        image=measured.image,
        precision=measured.precision,
        influences=inputs.influences,
        clips=baked_clips(inputs, grids, skins, poses, measured, options.tolerances),
        meshes=skins.meshes,
        diagonals=skins.diagonals,
        scene_diagonal=skins.scene_diagonal,
        influence_stats=skins.stats,
        texture_drift=measured.drift,
        fit_error=measured.fit_error,
        warnings=warnings,
        root_bone=poses.root,
        lod_error=lod_errors(measured.errors, skins.offsets, skins.diagonals),
    )
