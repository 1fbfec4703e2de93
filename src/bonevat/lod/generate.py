"""Generated mesh LODs: each LOD-0 primitive simplified to a fraction of its triangles.

A LOD is an index subset of LOD 0: meshoptimizer collapses edges onto existing vertices, so every
vertex a LOD keeps is a LOD-0 vertex with its encoded skin unchanged, and the one bone texture
skins it exactly as it skins LOD 0. The kept vertices are compacted (in LOD-0 order) into a
primitive of the same layout.

What the simplifier weighs beside position (:func:`attributes`), per vertex:

- skin weights, as a dense vector over the bones the primitive uses (weight :data:`SKIN_WEIGHT`);
  where a primitive uses more bones than fit meshoptimizer's 32 attributes beside the normal and
  UV, the vectors are projected onto their leading principal directions (the projection that keeps
  the distances between weight vectors best);
- the normal (:data:`NORMAL_WEIGHT`) and UV (:data:`UV_WEIGHT`).

What it may not move (:func:`locked`): vertices on an attribute seam (one position, several
vertices: a UV, normal or skin split), vertices whose position another primitive also has (a
material border or a mesh touching another), and both ends of every edge across which the
strongest bone changes (bone boundaries, as Unreal's "Enforce Bone Boundaries" keeps them).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from bonevat.baked import EncodedMesh, EncodedPrimitive
from bonevat.lod.simplify import MAX_ATTRIBUTES, simplify_with_attributes

#: meshoptimizer weighs an attribute change of 1/weight over a distance d like a move of d.
#: Skin weights and UVs run over [0, 1]: 1.0 (meshoptimizer's README suggests about 1 for
#: normalised attributes); normals 0.5, its README's example for normals.
SKIN_WEIGHT = 1.0
UV_WEIGHT = 1.0
NORMAL_WEIGHT = 0.5
TRIANGLES = 4


@dataclass(frozen=True)
class Locks:
    """Which kinds of vertex the simplifier keeps in place (all by default)."""

    seams: bool = True
    bone_boundaries: bool = True


@dataclass
class PrimitiveLod:
    """One primitive of a LOD. source_vertices : (V',) the LOD-0 vertex each vertex is."""

    primitive: EncodedPrimitive
    source_vertices: np.ndarray
    target_triangles: int


@dataclass
class MeshLod:
    """One mesh item at one level: the encoded mesh and how far the simplifier got."""

    mesh: EncodedMesh
    primitives: list[PrimitiveLod]
    triangles: int
    lod0_triangles: int
    target_triangles: int

    @property
    def reached(self) -> float:
        """LOD triangles as a fraction of LOD 0's (1.0 for an item without triangles)."""
        return self.triangles / self.lod0_triangles if self.lod0_triangles else 1.0

    @property
    def vertex_attribute_bytes(self) -> int:
        return int(sum(a.nbytes for p in self.mesh.primitives for a in p.attributes.values()))


def triangle_count(p: EncodedPrimitive) -> int:
    n = len(p.indices) if p.indices is not None else len(p.positions)
    if p.mode == TRIANGLES:
        return n // 3
    return max(n - 2, 0) if p.mode in (5, 6) else 0


def generate(
    meshes: list[EncodedMesh], bound, fraction: float, locks: Locks | tuple[Locks, ...] = Locks()
) -> list[MeshLod]:
    """Every mesh at ``fraction`` of its triangles. bound : per mesh the list of the rig's bound
    primitives (:class:`bonevat.rig.BoundPrimitive`, bones and weights), parallel to ``meshes``.
    locks : what stays in place, or a sequence of them tried in turn while a primitive is above
    its target (each pass simplifies the last one's result, so what the earlier locks kept goes
    last)."""
    stages = (locks,) if isinstance(locks, Locks) else tuple(locks)
    shared = shared_positions(meshes)
    out = []
    for mesh, bprims in zip(meshes, bound, strict=True):
        prims = [
            simplify_primitive(p, bp, fraction, stages, shared)
            for p, bp in zip(mesh.primitives, bprims, strict=True)
        ]
        out.append(
            MeshLod(
                dataclasses.replace(mesh, primitives=[p.primitive for p in prims]),
                prims,
                sum(triangle_count(p.primitive) for p in prims),
                sum(triangle_count(p) for p in mesh.primitives),
                sum(p.target_triangles for p in prims),
            )
        )
    return out


def simplify_primitive(
    p: EncodedPrimitive, bp, fraction: float, stages: tuple[Locks, ...], shared
) -> PrimitiveLod:
    """``p`` at ``fraction`` of its triangles (a primitive that is not a triangle list: unchanged)."""
    if p.mode != TRIANGLES:
        return PrimitiveLod(p, np.arange(len(p.positions)), triangle_count(p))
    indices = p.indices if p.indices is not None else np.arange(len(p.positions), dtype=np.uint32)
    tris = len(indices) // 3
    if tris == 0:
        return PrimitiveLod(p, np.arange(len(p.positions)), 0)
    target = max(1, round(fraction * tris))
    current = weld(p)[indices]
    attrs, weights = attributes(p, bp)
    for locks in stages:
        lock = locked(p, bp, current, locks, shared)
        fewer = simplify_with_attributes(current, p.positions, attrs, weights, lock, 3 * target).indices
        if len(fewer) == 0:  # nothing left would be an empty primitive, which glTF does not allow
            break
        current = fewer
        if len(current) <= 3 * target:
            break
    return compact(p, current, target)


def compact(p: EncodedPrimitive, indices: np.ndarray, target: int) -> PrimitiveLod:
    """The primitive holding only the vertices ``indices`` uses, in LOD-0 order."""
    used = np.unique(indices)
    remap = np.searchsorted(used, indices).astype(np.uint32)

    def take(a):
        return None if a is None else np.ascontiguousarray(a[used])

    prim = dataclasses.replace(
        p,
        positions=take(p.positions),
        normals=take(p.normals),
        tangents=take(p.tangents),
        uv0=take(p.uv0),
        attributes={k: take(v) for k, v in p.attributes.items()},
        indices=remap,
    )
    return PrimitiveLod(prim, used, target)


def weld(p: EncodedPrimitive) -> np.ndarray:
    """(V,) for each vertex the first vertex with exactly the same data (position, normal, tangent,
    UV and encoded skin): duplicates are one vertex to the simplifier."""
    cols = [p.positions, p.normals, p.tangents, p.uv0, *p.attributes.values()]
    rows = np.concatenate(
        [np.ascontiguousarray(a).reshape(len(p.positions), -1).view(np.uint8) for a in cols if a is not None],
        axis=1,
    )
    _, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
    return first[inverse.ravel()].astype(np.uint32)


def skin_vectors(bones: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(V, K) each vertex's weights as a dense vector over the K bones the primitive uses."""
    used, col = np.unique(bones, return_inverse=True)
    col = col.reshape(bones.shape)
    dense = np.zeros((len(bones), len(used)))
    np.add.at(dense, (np.arange(len(bones))[:, None], col), weights)
    return dense


def project(vectors: np.ndarray, dims: int) -> np.ndarray:
    """``vectors`` (V, K) onto their ``dims`` leading principal directions (unchanged if K <= dims).
    An orthonormal projection: distances between vectors shrink by the dropped components only."""
    if vectors.shape[1] <= dims:
        return vectors
    centred = vectors - vectors.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return centred @ vt[:dims].T


def attributes(p: EncodedPrimitive, bp) -> tuple[np.ndarray, np.ndarray]:
    """(V, A) attribute values and (A,) weights for the simplifier: normal, UV, skin weights."""
    cols, weights = [], []
    if p.normals is not None:
        cols.append(p.normals.astype(np.float64))
        weights += [NORMAL_WEIGHT] * 3
    if p.uv0 is not None:
        cols.append(p.uv0.astype(np.float64))
        weights += [UV_WEIGHT] * 2
    skin = project(skin_vectors(bp.bones, bp.weights), MAX_ATTRIBUTES - len(weights))
    cols.append(skin)
    weights += [SKIN_WEIGHT] * skin.shape[1]
    return np.concatenate(cols, axis=1), np.asarray(weights)


def major_bones(bp) -> np.ndarray:
    """(V,) each vertex's strongest bone."""
    return bp.bones[np.arange(len(bp.bones)), np.argmax(bp.weights, axis=1)]


def position_keys(positions: np.ndarray) -> np.ndarray:
    """(V,) an id per distinct position (exact float32 equality)."""
    _, inverse = np.unique(np.ascontiguousarray(positions, dtype=np.float32), axis=0, return_inverse=True)
    return inverse.ravel()


def shared_positions(meshes: list[EncodedMesh]) -> set[bytes]:
    """Positions that vertices of more than one primitive hold (material borders, meshes that touch)."""
    owners: dict[bytes, int] = {}
    shared: set[bytes] = set()
    k = 0
    for mesh in meshes:
        for p in mesh.primitives:
            rows = np.unique(np.ascontiguousarray(p.positions, dtype=np.float32), axis=0)
            for key in map(bytes, rows):
                if owners.setdefault(key, k) != k:
                    shared.add(key)
            k += 1
    return shared


def locked(p: EncodedPrimitive, bp, indices: np.ndarray, locks: Locks, shared: set[bytes]) -> np.ndarray:
    """(V,) bool: the vertices the simplifier keeps in place (see the module's docstring).
    indices : the welded triangle list."""
    lock = np.zeros(len(p.positions), bool)
    pos = np.ascontiguousarray(p.positions, dtype=np.float32)
    if locks.seams:
        used = np.unique(indices)
        keys = position_keys(pos[used])
        count = np.bincount(keys)
        lock[used[count[keys] > 1]] = True  # one position, several vertices: a seam
        if shared:
            lock[used] |= np.fromiter((bytes(r) in shared for r in pos[used]), bool, len(used))
    if locks.bone_boundaries:
        major = major_bones(bp)
        tri = indices.reshape(-1, 3)
        edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
        cross = major[edges[:, 0]] != major[edges[:, 1]]
        lock[edges[cross].ravel()] = True
    return lock
