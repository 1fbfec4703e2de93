"""Coincident vertices with different second index pairs, told apart where engines look.

An engine that simplifies meshes into LODs first merges vertices that sit at the same place and
look alike, and a LOD's triangles then use one of them for all. Godot's scene importer does this
(``ImporterMesh::generate_lods``, scene/resources/3d/importer_mesh.cpp, on by default): it merges
vertices with the same position, UV and UV2, close normals, the same tangent sign and, in the
current source (not 4.4's), the same vertex colour, but never compares CUSTOM0, where a wide11
bake keeps i2 and i3 (TEXCOORD_2). Two coincident vertices that differ only there would swap bones at LOD > 0.

COLOR_0's alpha byte carries nothing in the wide11 layout (no shader or decoder reads it), so the
encoder spends it on this: among the vertices of a primitive that share one exact position, each
distinct TEXCOORD_2 gets its own alpha, 255, 254, … in order of first appearance. Vertices that
no other vertex shares a position with, or whose coincident neighbours carry the same TEXCOORD_2,
keep 255. A merge that compares colour then keeps them apart; one that does not (Godot 4.4 and
older) still merges them, which docs/engines/godot.md says to switch LOD generation off for.
"""

from __future__ import annotations

import numpy as np


def tag_coincident(positions: np.ndarray, color: np.ndarray, texcoord2: np.ndarray) -> int:
    """Set, in place, COLOR_0's alpha (uint8) of coincident vertices that differ in TEXCOORD_2;
    returns how many vertices were tagged. ValueError if one position holds over 255 distinct pairs."""
    pos = np.ascontiguousarray(positions, np.float32)
    if not len(pos):
        return 0
    keys = pos.view(np.dtype((np.void, 12))).ravel()
    _, group, counts = np.unique(keys, return_inverse=True, return_counts=True)
    tagged = 0
    for g in np.flatnonzero(counts > 1):
        members = np.flatnonzero(group == g)
        pairs = np.ascontiguousarray(texcoord2[members], np.float32).view(np.dtype((np.void, 8))).ravel()
        _, first, which = np.unique(pairs, return_index=True, return_inverse=True)
        if len(first) == 1:
            continue
        if len(first) > 255:
            raise ValueError(f"{len(first)} TEXCOORD_2 pairs share one position (255 at most)")
        rank = np.argsort(np.argsort(first))  # 0 for the pair that appears first
        color[members, 3] = (255 - rank[which.ravel()]).astype(color.dtype)
        tagged += int(np.count_nonzero(rank[which.ravel()]))
    return tagged
