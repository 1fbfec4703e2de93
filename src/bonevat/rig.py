"""From a scene graph to a character: one skeleton (the bones) and the meshes bound to it.

Every skinned mesh of the default scene contributes its skin's joints to one bone list. A mesh
rigidly parented to a joint (or below one) becomes a single-influence part; if a non-joint node
between it and that joint is animated, that node becomes a bone of its own so the animation is kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from bonevat.anim.pose import animated_nodes, rest_world_matrices
from bonevat.anim.transforms import compose_trs, decompose_trs, normal_matrix
from bonevat.errors import BakeWarning, InputError
from bonevat.model import Primitive, Scene
from bonevat.tolerances import DEFAULT, SINGULAR_TOLERANCE, Tolerances


@dataclass
class Skeleton:
    """The bones every bound mesh shares.

    names : B bone names; parents : (B,) int bone index or -1; nodes : (B,) int scene node index
    inverse_binds : (B, 4, 4) float64, mesh space → bone space at the bind pose
    """

    names: list[str]
    parents: np.ndarray
    nodes: np.ndarray
    inverse_binds: np.ndarray

    @property
    def count(self) -> int:
        return len(self.names)

    @cached_property
    def bind_matrices(self) -> np.ndarray:
        """(B, 4, 4) bone → mesh space at the bind pose (computed once: a bake reads it for every
        clip and measurement, and a batched 4×4 inverse costs far more than its arithmetic where
        a multithreaded LAPACK shares its cores with other work)."""
        out = np.linalg.inv(self.inverse_binds)
        out.flags.writeable = False
        return out

    @cached_property
    def pivots(self) -> np.ndarray:
        """(B, 3) each bone's origin in mesh space at the bind pose, rounded to float16.

        Rounded so the pivot row holds it exactly in either texture precision: the encoder and
        every decoder then use the very same pivot, and its rounding cancels out. A pivot beyond
        float16's range stays as it is (such a rig bakes as float32).
        """
        p = self.bind_matrices[:, :3, 3]
        with np.errstate(over="ignore"):
            half = p.astype(np.float16).astype(np.float64)
        # beyond float16's range the pivot stays exact; such a bake overflows float16 and is float32
        out = np.where(np.isfinite(half), half, p)
        out.flags.writeable = False
        return out


@dataclass
class BoundPrimitive:
    """A primitive in the bind pose, in the scene frame, with its influences on skeleton bones.

    positions : (V, 3) float64; normals : (V, 3) or None; tangents : (V, 4) or None
    bones : (V, N) int64 skeleton bone indices; weights : (V, N) float64
    """

    source: Primitive
    positions: np.ndarray
    normals: np.ndarray | None
    tangents: np.ndarray | None
    bones: np.ndarray
    weights: np.ndarray


@dataclass
class BoundMesh:
    """One mesh instance (a node of the scene) bound to the skeleton."""

    name: str
    node: int
    rigid: bool
    primitives: list[BoundPrimitive]

    @property
    def vertex_count(self) -> int:
        return sum(len(p.positions) for p in self.primitives)


@dataclass
class Character:
    scene: Scene
    skeleton: Skeleton
    meshes: list[BoundMesh]
    warnings: list[BakeWarning] = field(default_factory=list)
    #: (4, 4) the similarity M that carried the source's bind space into the scene frame
    bind_to_scene: np.ndarray = field(default_factory=lambda: np.eye(4))
    #: every source scene when several were combined (the first is ``scene``); empty for one
    sources: list[Scene] = field(default_factory=list)


def _scene_nodes(scene: Scene) -> list[int]:
    out, stack = [], list(reversed(scene.roots))
    while stack:
        i = stack.pop()
        out.append(i)
        stack.extend(reversed(scene.nodes[i].children))
    return out


def _transform_frame(m: np.ndarray, positions, normals, tangents):
    """Positions, normals and tangents carried through the affine ``m`` (4, 4)."""
    a = m[:3, :3]
    pos = positions @ a.T + m[:3, 3]
    nrm = tan = None
    if normals is not None:
        nrm = normals @ normal_matrix(a).T
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
    if tangents is not None:
        tan = tangents.copy()
        xyz = tan[:, :3] @ a.T
        tan[:, :3] = xyz / np.maximum(np.linalg.norm(xyz, axis=1, keepdims=True), 1e-30)
        tan[:, 3] *= np.sign(np.linalg.det(a)) or 1.0
    return pos, nrm, tan


def _require_invertible(m: np.ndarray, scene: Scene, node: int, path: str) -> None:
    """A rigid mesh is bound through its node's rest transform, which must be invertible."""
    a = m[:3, :3]
    if not abs(np.linalg.det(a)) > SINGULAR_TOLERANCE * float(np.abs(a).max()) ** 3:
        raise InputError(
            path,
            f"node {node} '{scene.nodes[node].name}' has a singular rest transform (a zero scale), "
            "so the rigid mesh below it cannot be bound",
        )


def build_character(scene: Scene, tol: Tolerances = DEFAULT) -> Character:
    """Gather the skeleton and every mesh bound to it. Raises InputError when nothing is skinned."""
    path = scene.path
    in_scene = _scene_nodes(scene)
    skinned = [i for i in in_scene if scene.nodes[i].mesh is not None and scene.nodes[i].skin is not None]
    if not skinned:
        raise InputError(
            path,
            "no skinned mesh in the default scene: nothing to bake",
            "bonevat bakes meshes bound to a skin",
        )
    warnings: list[BakeWarning] = []

    # Bones: the joints of every skin in use, in order of first appearance.
    bone_of_node: dict[int, int] = {}
    ibms: list[np.ndarray] = []
    for skin_index in dict.fromkeys(scene.nodes[i].skin for i in skinned):
        skin = scene.skins[skin_index]
        for j, node in enumerate(skin.joints):
            node = int(node)
            if node in bone_of_node:
                err = np.abs(ibms[bone_of_node[node]] - skin.inverse_binds[j]).max()
                if err > tol.bind_match * max(1.0, np.abs(skin.inverse_binds[j]).max()):
                    raise InputError(
                        path,
                        f"skins disagree on the bind pose of joint '{scene.nodes[node].name}' "
                        f"(inverse bind matrices differ by {err:.3g})",
                        "bake each skin separately",
                    )
                continue
            bone_of_node[node] = len(ibms)
            ibms.append(skin.inverse_binds[j])

    rest_world = rest_world_matrices(scene)
    animated = set().union(*(animated_nodes(c) for c in scene.clips)) if scene.clips else set()

    def nearest_bone(node: int) -> int | None:
        while node >= 0:
            if node in bone_of_node:
                return node
            node = scene.nodes[node].parent
        return None

    meshes: list[BoundMesh] = []
    rigid_nodes = [i for i in in_scene if scene.nodes[i].mesh is not None and scene.nodes[i].skin is None]
    rigid_plan: list[tuple[int, int]] = []
    for n in rigid_nodes:
        j = nearest_bone(n)
        if j is None:
            warnings.append(
                BakeWarning(
                    "unbound-mesh",
                    f"mesh node '{scene.nodes[n].name}' is neither skinned nor below a joint; not baked",
                    1.0,
                )
            )
            continue
        k, chain_animated = n, False
        while k != j:
            chain_animated |= k in animated
            k = scene.nodes[k].parent
        _require_invertible(rest_world[j], scene, j, path)
        if chain_animated:
            _require_invertible(rest_world[n], scene, n, path)
            bone_of_node[n] = len(ibms)
            ibms.append(np.linalg.inv(rest_world[n]))
            j = n
        rigid_plan.append((n, j))

    nodes = np.array(sorted(bone_of_node, key=bone_of_node.get), dtype=np.int64)
    parents = np.full(len(nodes), -1, dtype=np.int64)
    for b, node in enumerate(nodes):
        p = scene.nodes[int(node)].parent
        while p >= 0 and p not in bone_of_node:
            p = scene.nodes[p].parent
        parents[b] = bone_of_node[p] if p >= 0 else -1
    skeleton = Skeleton([scene.nodes[int(n)].name for n in nodes], parents, nodes, np.array(ibms))

    unweighted = 0
    for n in skinned:
        node = scene.nodes[n]
        skin = scene.skins[node.skin]
        to_bone = np.array([bone_of_node[int(j)] for j in skin.joints], dtype=np.int64)
        fallback_node = nearest_bone(n)
        fallback = (
            bone_of_node[fallback_node] if fallback_node is not None else int(np.flatnonzero(parents < 0)[0])
        )
        prims = []
        for pi, prim in enumerate(scene.meshes[node.mesh].primitives):
            if prim.joints is None:
                raise InputError(
                    path,
                    f"mesh '{scene.meshes[node.mesh].name}' primitive {pi} is "
                    "on a skin but has no JOINTS_0/WEIGHTS_0",
                )
            w = prim.weights.copy()
            if not np.all(np.isfinite(w)):
                raise InputError(path, f"mesh '{scene.meshes[node.mesh].name}' has non-finite weights")
            j = prim.joints
            live = w > 0
            if np.any(live & ((j < 0) | (j >= len(to_bone)))):
                raise InputError(
                    path,
                    f"mesh '{scene.meshes[node.mesh].name}' uses joint indices "
                    f"beyond its skin's {len(to_bone)} joints",
                )
            bones = to_bone[np.clip(j, 0, len(to_bone) - 1)]
            w = np.where(live, w, 0.0)
            empty = ~live.any(axis=1)
            if empty.any():
                unweighted += int(empty.sum())
                bones[empty, 0] = fallback
                w[empty, 0] = 1.0
            prims.append(BoundPrimitive(prim, prim.positions, prim.normals, prim.tangents, bones, w))
        meshes.append(BoundMesh(node.name, n, False, prims))
    if unweighted:
        warnings.append(
            BakeWarning(
                "unweighted-vertices",
                f"{unweighted} vertices have no weight; bound to their node's joint or the root",
                float(unweighted),
            )
        )

    for n, j in rigid_plan:
        b = bone_of_node[j]
        m = skeleton.bind_matrices[b] @ np.linalg.inv(rest_world[j]) @ rest_world[n]
        prims = []
        for prim in scene.meshes[scene.nodes[n].mesh].primitives:
            pos, nrm, tan = _transform_frame(m, prim.positions, prim.normals, prim.tangents)
            v = len(pos)
            prims.append(BoundPrimitive(prim, pos, nrm, tan, np.full((v, 1), b, np.int64), np.ones((v, 1))))
        meshes.append(BoundMesh(scene.nodes[n].name, n, True, prims))

    if skeleton.count > 2048:
        raise InputError(
            path,
            f"the skeleton has {skeleton.count} bones; bonevat packs at most 2048",
            "split the character into several skeletons",
        )
    for note in dict.fromkeys(scene.notes):
        warnings.append(BakeWarning("ignored", note, 0.0))
    frame = scene_frame(skeleton, rest_world)
    return Character(
        scene, to_frame(skeleton, frame), [_mesh_to_frame(m, frame) for m in meshes], warnings, frame
    )


def scene_frame(skeleton: Skeleton, rest_world: np.ndarray) -> np.ndarray:
    """(4, 4) similarity carrying bind space into the scene frame of the first root bone at rest.

    Bind space is wherever the exporter put the mesh (often the scene itself; sometimes 100× larger
    under a 0.01 armature scale, or Z-up under a rotated armature). Expressing the encoded mesh,
    the pivots and the deltas in the scene frame instead changes no skinned result (D·v =
    (D·M⁻¹)·(M·v)), but makes the stored translations small for in-place clips, so float16 holds
    them finely, and gives engines a static mesh at the size and orientation the scene shows.
    """
    root = int(np.flatnonzero(skeleton.parents < 0)[0])
    rest = rest_world[skeleton.nodes[root]] @ skeleton.inverse_binds[root]
    t, q, s = decompose_trs(rest)
    scale = float(np.abs(s).mean())
    if not np.isfinite(scale) or scale <= 0:
        return np.eye(4)
    return compose_trs(t, q, np.full(3, scale))


def to_frame(skeleton: Skeleton, frame: np.ndarray) -> Skeleton:
    """The skeleton with its inverse binds taking ``frame``-space points (IBM · M⁻¹)."""
    return Skeleton(
        skeleton.names, skeleton.parents, skeleton.nodes, skeleton.inverse_binds @ np.linalg.inv(frame)
    )


def _mesh_to_frame(mesh: BoundMesh, frame: np.ndarray) -> BoundMesh:
    prims = []
    for bp in mesh.primitives:
        pos, nrm, tan = _transform_frame(frame, bp.positions, bp.normals, bp.tangents)
        prims.append(BoundPrimitive(bp.source, pos, nrm, tan, bp.bones, bp.weights))
    return BoundMesh(mesh.name, mesh.node, mesh.rigid, prims)
