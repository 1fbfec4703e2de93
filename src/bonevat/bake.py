"""The bake: a source file in, a bone texture, encoded meshes and their metadata out (in memory).

:func:`bake` is pure apart from reading the source; :mod:`bonevat.output` writes the result. It is
a short sequence of stages (:mod:`bonevat.stages`), each a function from the data before it to a
dataclass of its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bonevat.baked import (
    HALF_MAX,
    PRECISIONS,
    VERTEX_VAT_BYTES_PER_VERTEX_FRAME,
    BakedClip,
    BakeOptions,
    BakeResult,
    EncodedMesh,
    EncodedPrimitive,
    vertex_vat_bytes,
)
from bonevat.encode.optweights import ClipFrames
from bonevat.jit import kernels_for
from bonevat.keyrate import remembered_key_grids
from bonevat.lod.levels import with_authored_lods, with_mesh_lods
from bonevat.lod.switch import with_lod_errors
from bonevat.rig import Character
from bonevat.stages.grids import fit_texture, forced_grids, measured_grids
from bonevat.stages.inputs import read_inputs
from bonevat.stages.poses import extract_root_motion, sample
from bonevat.stages.precision import choose_precision
from bonevat.stages.report import bake_warnings
from bonevat.stages.result import bake_result
from bonevat.stages.rootplan import extracts_for_certain
from bonevat.stages.skins import encode_skins, rig_influences
from bonevat.stages.texels import encode_texels, fits, plan

__all__ = [
    "HALF_MAX",
    "PRECISIONS",
    "VERTEX_VAT_BYTES_PER_VERTEX_FRAME",
    "BakeOptions",
    "BakeResult",
    "BakedClip",
    "EncodedMesh",
    "EncodedPrimitive",
    "RigVertices",
    "bake",
    "rig_vertices",
    "vertex_vat_bytes",
]


def bake(source: str | Path | Sequence[str | Path], options: BakeOptions | None = None) -> BakeResult:
    """Bake ``source`` (a .glb/.gltf, or several sharing one skeleton: meshes and animation-only
    files, see :mod:`bonevat.combine`) with ``options`` (default: ``BakeOptions()``). Raises
    InputError for unbakeable input."""
    options = options or BakeOptions()
    sources = [source] if isinstance(source, str | Path) else list(source)
    inputs = read_inputs(sources, options)
    with kernels_for(_work(inputs)), remembered_key_grids():
        return _bake(options, inputs)


def _work(inputs) -> int:
    """The bake's size as :func:`bonevat.jit.kernels_for` weighs it: vertices × the frames its clips
    would have at 30 fps, the smallest rate the bake chooses."""
    vertices = sum(m.vertex_count for m in inputs.character.meshes)
    frames = sum(round(c.duration * 30.0) + 1 for c in inputs.clips)
    return vertices * frames


def _bake(options: BakeOptions, inputs) -> BakeResult:
    character = inputs.character
    if options.fps is None:
        probe = rig_influences(character)
        sections = not extracts_for_certain(options, character, inputs.clips, probe)
        grids = measured_grids(options, character, inputs.clips, probe, sections)
        grids = fit_texture(grids, inputs.clips, lambda frames: fits(options, character, frames))
    else:
        grids = forced_grids(inputs.clips, options.fps)
    plan(options, character, sum(g.grid.count for g in grids))  # too large: refused before sampling
    skins, poses, poses_for_weights = _sampled(options, inputs, grids)
    if poses.root is not None and any(g.grid.sectioned for g in grids):
        # the root curve's ramp runs on even frames: clips in sections go back to their even grid
        # (where bonevat.stages.rootplan could not tell before sampling that the bake extracts)
        grids = [g.uniform if g.grid.sectioned else g for g in grids]
        skins, poses, poses_for_weights = _sampled(options, inputs, grids)
    texels = encode_texels(options, character, poses)
    measured = choose_precision(options, character.skeleton, skins, poses, texels, inputs.path)
    warnings = bake_warnings(inputs, grids, skins, poses, texels, measured, options)
    result = bake_result(options, inputs, grids, skins, poses, texels, measured, warnings)
    if inputs.authored is not None:
        result = with_authored_lods(result, inputs.authored, poses_for_weights)
    else:
        result = with_mesh_lods(result, options.lods, options.lod_lock)
    return with_lod_errors(result)


def _sampled(options: BakeOptions, inputs, grids):
    """The skins of the clips sampled on their grids (8-bit weights rounded for the sampled poses;
    the vertex mode skins without them), the poses with root motion extracted or kept, and the
    sampled poses the weights were rounded for (None in the vertex mode; every clip's frames read
    as one run, :class:`bonevat.encode.optweights.ClipFrames`, not copied into one array)."""
    character = inputs.character
    sampled = sample(character, inputs.clips, grids)
    poses_for_weights = ClipFrames(sampled) if options.mode != "vertex" else None
    skins = encode_skins(character, inputs.influences, options.weight_bits, poses_for_weights)
    return skins, extract_root_motion(options, character, sampled, skins), poses_for_weights


@dataclass(frozen=True)
class RigVertices:
    """Every bound vertex as the rig skins it (all influences, weights as given), in bake order:
    what ``--mode vertex`` bakes per frame. positions, normals : (V, 3); bones, weights : (V, N)."""

    positions: np.ndarray
    normals: np.ndarray
    bones: np.ndarray
    weights: np.ndarray

    def encoder(self):
        from bonevat.encode.bones import encode_vertex

        return lambda deltas, pivots: encode_vertex(
            deltas, self.positions, self.normals, self.bones, self.weights
        )


def rig_vertices(character: Character) -> RigVertices:
    prims = [bp for m in character.meshes for bp in m.primitives]
    width = max(bp.bones.shape[1] for bp in prims)
    return RigVertices(
        np.concatenate([bp.positions for bp in prims]),
        np.concatenate(
            [bp.normals if bp.normals is not None else np.zeros_like(bp.positions) for bp in prims]
        ),
        np.concatenate([np.pad(bp.bones, ((0, 0), (0, width - bp.bones.shape[1]))) for bp in prims]),
        np.concatenate([np.pad(bp.weights, ((0, 0), (0, width - bp.weights.shape[1]))) for bp in prims]),
    )
