"""Several sources, one skeleton: meshes bound to it and animation-only files, matched by joint name.

The first source with a skinned mesh is the reference: its skeleton (hierarchy, bind pose, rest
pose) is the bake's. Every other source must name the same joints with the same parents; its bind
pose is compared bone by bone, and a mesh bound at another bind pose is refused unless ``rebind``,
which gives each joint whose bind pose differs a variant bone: the same node (so the same
animation), that source's inverse bind matrix. Clips of every source are retargeted to
the reference's nodes by name; channels of joints the reference lacks are reported and ignored,
and joints without channels hold the reference's rest pose.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from bonevat.errors import BakeWarning, InputError
from bonevat.io.sources import read_source
from bonevat.model import Clip, Scene
from bonevat.rig import BoundMesh, BoundPrimitive, Character, Skeleton, _transform_frame, build_character
from bonevat.tolerances import DEFAULT, Tolerances


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle between the (orthonormalised) linear parts of two stacks of 4×4 matrices."""

    def rot(m):
        u, _, vt = np.linalg.svd(m[..., :3, :3])
        return u @ vt

    rel = rot(a) @ np.swapaxes(rot(b), -1, -2)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _raw_binds(character: Character) -> np.ndarray:
    """(B, 4, 4) bone → bind space of the source file (before the scene frame M)."""
    return np.linalg.inv(character.bind_to_scene) @ character.skeleton.bind_matrices


def _retarget(clip: Clip, scene: Scene, ref: Scene, path: str, notes: list[BakeWarning]) -> Clip:
    by_name = {n.name: i for i, n in enumerate(ref.nodes)}
    channels, unknown = [], set()
    for ch in clip.channels:
        name = scene.nodes[ch.node].name
        if name in by_name:
            channels.append(replace(ch, node=by_name[name]))
        else:
            unknown.add(name)
    if unknown:
        listed = ", ".join(sorted(unknown)[:6]) + (" …" if len(unknown) > 6 else "")
        notes.append(
            BakeWarning(
                "unknown-joints",
                f"{Path(path).name}: clip '{clip.name}' animates "
                f"{len(unknown)} nodes the skeleton lacks ({listed}); ignored",
                len(unknown),
            )
        )
    return Clip(clip.name, channels, clip.start, clip.end)


def combine(paths: list[str | Path], rebind: bool = False, tol: Tolerances = DEFAULT) -> Character:
    """One character from several sources sharing a skeleton. Raises InputError naming the file,
    the joints and the mismatch when they do not share it."""
    scenes = [read_source(p) for p in paths]
    if len(scenes) == 1:
        return build_character(scenes[0], tol)
    characters: list[Character | None] = []
    for scene in scenes:
        skinned = any(n.mesh is not None and n.skin is not None for n in scene.nodes)
        characters.append(build_character(scene, tol) if skinned else None)
    if not any(characters):
        raise InputError(paths[0], "no source has a skinned mesh: nothing to bake")
    first = next(i for i, c in enumerate(characters) if c is not None)
    ref = characters[first]
    ref_names = {n: i for i, n in enumerate(ref.skeleton.names)}
    ref_binds = _raw_binds(ref)
    ref_parent = {
        n: (ref.skeleton.names[p] if p >= 0 else None)
        for n, p in zip(ref.skeleton.names, ref.skeleton.parents, strict=True)
    }
    scale = float(np.cbrt(abs(np.linalg.det(ref.bind_to_scene[:3, :3]))))
    diagonal = _diagonal(ref)
    warnings = list(ref.warnings)
    meshes = [_prefixed(m, scenes[first].path) for m in ref.meshes]
    names, parents = list(ref.skeleton.names), [int(p) for p in ref.skeleton.parents]
    nodes, ibms = [int(n) for n in ref.skeleton.nodes], list(ref.skeleton.inverse_binds)
    clips: list[Clip] = []
    seen_clips: set[str] = set()

    def add_clip(clip: Clip, path: str) -> None:
        name = clip.name if clip.name not in seen_clips else f"{clip.name} ({Path(path).stem})"
        seen_clips.add(name)
        clips.append(replace(clip, name=name))

    for i, (scene, ch) in enumerate(zip(scenes, characters, strict=True)):
        for clip in scene.clips:
            add_clip(
                clip if i == first else _retarget(clip, scene, ref.scene, scene.path, warnings), scene.path
            )
        if ch is None or i == first:
            continue
        path = scene.path
        missing = [n for n in ch.skeleton.names if n not in ref_names]
        used = {ch.skeleton.names[b] for m in ch.meshes for bp in m.primitives for b in np.unique(bp.bones)}
        lacking = sorted(used & set(missing))
        if lacking:
            raise InputError(path, f"its meshes use joints the skeleton lacks: {', '.join(lacking)}")
        for n, p in zip(ch.skeleton.names, ch.skeleton.parents, strict=True):
            parent = ch.skeleton.names[p] if p >= 0 else None
            if n in ref_names and parent is not None and parent in ref_names and ref_parent[n] != parent:
                raise InputError(
                    path,
                    f"joint '{n}' has parent '{parent}', the skeleton's has '{ref_parent[n]}'",
                    "the hierarchies must agree",
                )
        common = [b for b, n in enumerate(ch.skeleton.names) if n in ref_names]
        to_ref = np.array([ref_names.get(n, -1) for n in ch.skeleton.names])
        binds = _raw_binds(ch)
        dist = scale * np.linalg.norm(binds[common, :3, 3] - ref_binds[to_ref[common], :3, 3], axis=1)
        angle = _angle_deg(binds[common], ref_binds[to_ref[common]])
        off = [
            (common[k], ch.skeleton.names[common[k]], dist[k], angle[k])
            for k in range(len(common))
            if dist[k] > tol.rebind_distance_rel * diagonal or angle[k] > tol.rebind_angle_deg
        ]
        count_before = len(names)
        if off and not rebind:
            worst = sorted(off, key=lambda x: -x[2])[:4]
            listed = ", ".join(f"{n} ({d:.3g} units, {a:.2f}°)" for _, n, d, a in worst)
            raise InputError(
                path,
                f"is bound at another bind pose: {len(off)} joints differ, e.g. {listed}",
                "pass --rebind to bake its meshes with their own bind pose",
            )
        # --rebind: every joint whose bind pose differs gets a variant bone with this source's bind
        # pose (same node, so the same animation; its own inverse bind matrix). Exact: a delta
        # D = G · IBM depends on the bind pose, so no single pre-deformation of a vertex between two
        # such joints holds in every pose (measured on a knee bound 34° apart: 3.5e-2 of the
        # diagonal when the knee bends); the texture grows by 2 texels per variant per frame.
        to_mesh = to_ref.copy()
        used_here = used_bones(ch)
        for b, *_ in off:
            if b not in used_here:
                continue
            to_mesh[b] = len(names)
            names.append(f"{ch.skeleton.names[b]}@{Path(path).stem}")
            parents.append(int(ref.skeleton.parents[to_ref[b]]))
            nodes.append(int(ref.skeleton.nodes[to_ref[b]]))
            ibms.append(np.linalg.inv(binds[b]) @ np.linalg.inv(ref.bind_to_scene))
        if off:
            far, turn = max(d for _, _, d, _ in off), max(a for _, _, _, a in off)
            message = f"{Path(path).name}: bound at another bind pose ({len(off)} joints differ by up to "
            warnings.append(
                BakeWarning(
                    "rebind",
                    f"{message}{far:.3g} units, {turn:.2f}°); {len(names) - count_before} variant bones",
                    far,
                )
            )
        carry = ref.bind_to_scene @ np.linalg.inv(ch.bind_to_scene)  # its scene frame → the reference's
        for mesh in ch.meshes:
            prims = []
            for bp in mesh.primitives:
                pos, nrm, tan = _transform_frame(carry, bp.positions, bp.normals, bp.tangents)
                prims.append(BoundPrimitive(bp.source, pos, nrm, tan, to_mesh[bp.bones], bp.weights))
            meshes.append(_prefixed(BoundMesh(mesh.name, mesh.node, mesh.rigid, prims), path))
        warnings.extend(ch.warnings)
    scene = replace(ref.scene, clips=clips)
    skeleton = Skeleton(
        names, np.array(parents, dtype=np.int64), np.array(nodes, dtype=np.int64), np.array(ibms)
    )
    return Character(scene, skeleton, meshes, warnings, ref.bind_to_scene, sources=scenes)


def used_bones(character: Character) -> set[int]:
    """Skeleton bones that some vertex of the character depends on."""
    return {
        int(b) for m in character.meshes for bp in m.primitives for b in np.unique(bp.bones[bp.weights > 0])
    }


def _diagonal(character: Character) -> float:
    pos = np.concatenate([bp.positions for m in character.meshes for bp in m.primitives])
    return float(np.linalg.norm(pos.max(axis=0) - pos.min(axis=0)))


def _prefixed(mesh: BoundMesh, path: str) -> BoundMesh:
    return replace(mesh, name=f"{Path(path).stem}/{mesh.name}")
