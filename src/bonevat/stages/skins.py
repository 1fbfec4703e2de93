"""Stage 4: every mesh's skin packed into vertex attributes, and the sizes tolerances scale with.

The weights are rounded for positions over the sampled poses (:mod:`bonevat.encode.optweights`);
the diagonals are measured on the rest pose as the stored weights skin it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonevat.accuracy import VertexSet, diagonals, mesh_offsets, skin_in_blocks
from bonevat.baked import EncodedMesh, EncodedPrimitive
from bonevat.decode import unpack_influences
from bonevat.encode.layout import InfluenceLayout
from bonevat.encode.lodsafe import tag_coincident
from bonevat.encode.optweights import choose_roundings
from bonevat.encode.skin import InfluenceStats, encode_skin, merge_stats, strongest_influences
from bonevat.rig import Character
from bonevat.sample import rest_deltas


@dataclass
class Skins:
    """The encoded meshes and every vertex as the GPU decodes it.

    diagonals : (M,) each mesh's rest-pose diagonal; scene_diagonal : the whole character's;
    offsets : (M + 1,) first vertex of each mesh in ``vertices``; rest_world : (V, 3) rest pose.
    """

    meshes: list[EncodedMesh]
    vertices: VertexSet
    stats: InfluenceStats
    diagonals: np.ndarray
    scene_diagonal: float
    offsets: np.ndarray
    rest_world: np.ndarray

    @property
    def names(self) -> list[str]:
        return [m.name for m in self.meshes]


def encode_skins(character: Character, layout: InfluenceLayout, bits: int, poses: np.ndarray | None) -> Skins:
    """Encode every mesh; ``poses`` (F, B, 4, 4) are what 8-bit weights are rounded for (None: by
    largest remainder, as the vertex mode, which skins without weights, does)."""
    meshes, vs, stats = encode_meshes(character, layout, bits, poses)
    rest = rest_deltas(character)
    rest_world = skin_in_blocks(vs.positions, vs.bones, vs.weights, rest)
    diag = diagonals(vs, rest, len(meshes))
    scene_diag = float(np.linalg.norm(rest_world.max(0) - rest_world.min(0)))
    return Skins(meshes, vs, stats, diag, scene_diag, mesh_offsets(vs, len(meshes)), rest_world)


def encode_meshes(character: Character, layout: InfluenceLayout, bits: int = 8, deltas=None):
    """Encoded meshes, their VertexSet and influence stats. deltas : (F, B, 4, 4) sampled poses, or
    None: with them 8-bit weights are rounded for the least position error over those poses
    (:mod:`bonevat.encode.optweights`, w0 on its finer grid where the layout stores w0's low bits),
    else by largest remainder."""
    meshes, bones, weights, pos, owner, stats = [], [], [], [], [], []
    for mi, mesh in enumerate(character.meshes):
        prims = []
        for bp in mesh.primitives:
            b, w, st = strongest_influences(bp.bones, bp.weights)
            q, low = None, None
            if deltas is not None and bits == 8:
                q, low = choose_roundings(bp.positions, b, w, deltas, bits, steps=layout.w0_steps)
            attrs = encode_skin(b, w, layout, bits, q, low)
            if layout.name == "wide11" and bits == 8:  # keep LOD merges from fusing them
                tag_coincident(bp.positions, attrs["COLOR_0"], attrs["TEXCOORD_2"])
            db, dw = unpack_influences(
                attrs["COLOR_0"], attrs["TEXCOORD_1"], attrs.get("TEXCOORD_2"), layout.name
            )
            src = bp.source
            prims.append(
                EncodedPrimitive(
                    positions=bp.positions.astype(np.float32),
                    normals=None if bp.normals is None else bp.normals.astype(np.float32),
                    tangents=None if bp.tangents is None else bp.tangents.astype(np.float32),
                    uv0=None if src.uv0 is None else src.uv0.astype(np.float32),
                    attributes=attrs,
                    indices=src.indices,
                    material=src.material,
                    mode=src.mode,
                )
            )
            bones.append(db)
            weights.append(dw.astype(np.float64))
            pos.append(bp.positions)
            owner.append(np.full(len(bp.positions), mi))
            stats.append((st, mesh.rigid))
        meshes.append(EncodedMesh(mesh.name, mesh.rigid, prims))
    vs = VertexSet(np.concatenate(pos), np.concatenate(bones), np.concatenate(weights), np.concatenate(owner))
    return meshes, vs, merge_stats(stats)


def rig_influences(character: Character) -> VertexSet:
    """Every vertex with the rig's four strongest influences, weights unrounded (float64): what the
    frame-rate stage measures interpolation with, before the weights are rounded for the poses."""
    bones, weights, pos, owner = [], [], [], []
    for mi, mesh in enumerate(character.meshes):
        for bp in mesh.primitives:
            b, w, _ = strongest_influences(bp.bones, bp.weights)
            bones.append(b)
            weights.append(w)
            pos.append(bp.positions)
            owner.append(np.full(len(bp.positions), mi))
    return VertexSet(*(np.concatenate(a) for a in (pos, bones, weights, owner)))
