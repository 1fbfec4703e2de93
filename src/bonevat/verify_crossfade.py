"""``bonevat verify --crossfade``: the bake's cross-fades against the rig cross-faded joint by joint:
the mesh-space one (per-bone blend of two clips' mesh-space poses, :func:`bonevat.decode.pose_blend`)
and the joint-space one (every bone's parent-relative transform derived from the poses, blended and
composed, :func:`bonevat.decode.joint_pose_blend`), side by side.

The reference blends every joint's LOCAL transform between the two clips' poses (slerp of the
rotation along the short arc, lerp of translation and scale), composes the hierarchy and skins
the mesh with the rig's own skinning (every source influence, float64), as an engine's animation
graph blends two states. The bake cannot do that: it holds mesh-space transforms only, so it
blends them bone by bone. Where a parent's rotation differs between the clips, the child's
blended mesh-space transform departs from the composed one; that departure, plus every error of
the bake itself, is what these figures measure. The ends (w = 0 and w = 1: each clip alone, the
figures ``bonevat verify`` reports) stand beside them, so the blend's own share can be read off.
The joint-space fade blends as the reference does, so what remains of its figure is the bake's own
error (its ends) carried through the blend, plus whatever the rig animates between two bones (an
animated non-joint node folds into the child's local and blends as one).
"""

from __future__ import annotations

import numpy as np

from bonevat.anim.curves import evaluate
from bonevat.anim.pose import topological_order
from bonevat.anim.transforms import compose_trs, slerp
from bonevat.decode import (
    SKINNERS,
    blend_poses,
    joint_blend_texels,
    joint_skeleton,
    joint_texels,
    skin_dqs,
    skin_matrices,
)

#: Cross-fade weights measured, and phases of both clips (the same fraction of each duration, as
#: a synchronised transition plays them).
WEIGHTS = (0.25, 0.5, 0.75)
PHASES = 12


def _local_trs(scene, clip, times: np.ndarray, nodes: set[int]) -> dict[int, tuple]:
    """Each animated node's (translation, rotation, scale) : (T, ·) at clip-absolute ``times``;
    unanimated components keep their rest values."""
    by_node: dict[int, dict[str, np.ndarray]] = {}
    for ch in clip.channels:
        if ch.node in nodes:
            by_node.setdefault(ch.node, {})[ch.path] = evaluate(ch, times)
    out = {}
    for i, anim in by_node.items():
        node = scene.nodes[i]
        shape = (len(times),)
        out[i] = tuple(
            np.broadcast_to(anim.get(path, rest[None]), (*shape, len(rest)))
            for path, rest in (
                ("translation", node.translation),
                ("rotation", node.rotation),
                ("scale", node.scale),
            )
        )
    return out


def blended_deltas(character, clip_a, t_a: np.ndarray, clip_b, t_b: np.ndarray, w: float) -> np.ndarray:
    """(T, B, 4, 4) float64 mesh-space deltas of the rig cross-faded by w from clip_a at t_a to
    clip_b at t_b (clip-local seconds, (T,) each), every joint's local transform blended."""
    scene, sk = character.scene, character.skeleton
    needed: set[int] = set()
    for i in (int(n) for n in sk.nodes):
        while i >= 0 and i not in needed:
            needed.add(i)
            i = scene.nodes[i].parent
    ta = clip_a.start + np.minimum(t_a, clip_a.duration)
    tb = clip_b.start + np.minimum(t_b, clip_b.duration)
    pose_a, pose_b = _local_trs(scene, clip_a, ta, needed), _local_trs(scene, clip_b, tb, needed)
    count = len(ta)
    u = np.full(count, float(w))
    world = np.empty((count, len(scene.nodes), 4, 4))
    for i in topological_order(scene):
        if i not in needed:
            continue
        node = scene.nodes[i]
        if i in pose_a or i in pose_b:
            rest = (node.translation[None], node.rotation[None], node.scale[None])
            (pa, ra, sa), (pb, rb, sb) = pose_a.get(i, rest), pose_b.get(i, rest)
            ra, rb = np.broadcast_to(ra, (count, 4)), np.broadcast_to(rb, (count, 4))
            local = compose_trs(pa + (pb - pa) * w, slerp(ra, rb, u), sa + (sb - sa) * w)
            local = np.broadcast_to(local, (count, 4, 4))
        else:
            local = node.matrix[None]
        world[:, i] = local if node.parent < 0 else world[:, node.parent] @ local
    return world[:, sk.nodes] @ sk.inverse_binds[None]


def _rel_figures(rel: np.ndarray) -> dict:
    return {"max_rel_error": float(rel.max()), "p99_rel_error": float(np.percentile(rel, 99))}


def crossfade_figures(files, character, meshes, clips: dict, weights=WEIGHTS, phases: int = PHASES) -> dict:
    """Figures of every pair of the bake's clips (clip A before clip B in the bake; a bake of one
    clip fades it into itself half a period later, ``b_phase_offset`` 0.5):
    {"weights", "phases", "pairs": [{"a", "b", "weights": {w: {max_rel_error, p99_rel_error}},
    "ends": {...}, "meshes": [...]}]}, the errors relative to each mesh's diagonal over every
    vertex and phase; ``clips`` maps the bake's clip names to the source's clips."""
    tex = files.texture
    mode = tex.layout.mode
    pivots32 = tex.pivots
    metas = files.meta["clips"]
    names = [c["name"] for c in metas]
    f = np.arange(phases) / phases
    # with one clip, it fades into itself half a period later
    todo = [(a, b, 0.0) for i, a in enumerate(names) for b in names[i + 1 :]] or [(n, n, 0.5) for n in names]
    try:  # the joint-space fade (bv_pose_pass) needs the skeleton's bind matrices and parents
        skeleton = joint_skeleton(files.meta)
    except ValueError:
        skeleton = None
    pairs = []
    for na, nb, offset in todo:
        ca, cb = names.index(na), names.index(nb)
        ta, tb = f * metas[ca]["duration"], ((f + offset) % 1.0) * metas[cb]["duration"]
        poses_a = np.stack([tex.pose(ca, t, loop=False) for t in ta])
        poses_b = np.stack([tex.pose(cb, t, loop=False) for t in tb])
        row = {
            "a": na,
            "b": nb,
            "b_phase_offset": offset,
            "weights": {},
            "meshes": [{"name": mv.name} for mv in meshes],
        }
        if skeleton is not None:
            row["joint"] = {}
        ends: dict[str, list] = {}
        for w in (0.0, *weights, 1.0):
            deltas = blended_deltas(character, clips[na], ta, clips[nb], tb, w)
            spaces = {"mesh": blend_poses(mode, poses_a, poses_b, w)}
            if skeleton is not None:
                spaces["joint"] = joint_blend_texels(mode, skeleton, poses_a, poses_b, pivots32, w)
            rels = {space: [] for space in spaces}
            if mode == "dqs" and skeleton is not None:  # the rig's blend, skinned by dual quaternions
                rig_dq = joint_texels("dqs", deltas[..., : len(skeleton.parents), :3, :], pivots32)
                rels["dqs_skin"] = []
            for mv, mrow in zip(meshes, row["meshes"], strict=True):
                ref = skin_matrices(mv.positions64, mv.src_bones, mv.src_weights, deltas)
                refs = {space: ref for space in spaces}
                if "dqs_skin" in rels:
                    refs["dqs_skin"] = skin_dqs(mv.positions64, None, mv.src_bones, mv.src_weights, rig_dq)[0]
                for space, want in refs.items():
                    texels = spaces.get(space, spaces.get("joint"))
                    got, _ = SKINNERS[mode](mv.positions32, None, mv.bones, mv.weights32, texels, pivots32)
                    rel = np.linalg.norm(got.astype(np.float64) - want, axis=-1) / max(mv.diagonal, 1e-30)
                    rels[space].append(rel.ravel())
                    if w in weights:
                        key = f"{w:g}" if space == "mesh" else f"joint {w:g}"
                        mrow[key] = _rel_figures(rel)
            for space, parts in rels.items():
                rel = np.concatenate(parts)
                key = {"mesh": "weights", "joint": "joint", "dqs_skin": "joint_dqs_skin"}[space]
                if w in weights:
                    row.setdefault(key, {})[f"{w:g}"] = _rel_figures(rel)
                else:
                    ends.setdefault(key, []).append(rel)
        row["ends"] = _rel_figures(np.concatenate(ends.pop("weights")))
        for key, parts in ends.items():
            row[f"{key}_ends"] = _rel_figures(np.concatenate(parts))
        pairs.append(row)
    return {
        "weights": list(weights),
        "phases": phases,
        "mode": mode,
        "joint": skeleton is not None,
        "pairs": pairs,
    }


def crossfade_report(folder, weights=WEIGHTS, phases: int = PHASES) -> dict:
    """:func:`crossfade_figures` of the bake in ``folder`` against its recorded source(s), without
    the rest of ``bonevat verify`` (which checks the sources' hashes first)."""
    from bonevat.combine import combine
    from bonevat.io.bake_reader import read_bake
    from bonevat.lod.authored import split_authored
    from bonevat.output import source_path
    from bonevat.verify import _mesh_vertices

    files = read_bake(folder)
    meta = files.meta
    recorded = meta.get("sources") or [meta["source"]]
    paths = [source_path(folder, r) for r in recorded]
    character = combine(paths, rebind=meta.get("rebind", False))
    character, _ = split_authored(character, single_source=len(paths) == 1)
    meshes = _mesh_vertices(files, character, 4)
    clips = {c.name: c for c in character.scene.clips}
    return crossfade_figures(files, character, meshes, clips, weights, phases)


def crossfade_text(figures: dict) -> list[str]:
    """Lines of the verify table: per pair, max / p99 at each weight beside the ends, the
    mesh-space fade (bv_skin_blend) and, below it, the joint-space one (bv_pose_pass)."""
    ws = [f"{w:g}" for w in figures["weights"]]
    joint = figures.get("joint")
    lines = [
        f"  cross-fades ({figures['mode']}, vs the rig blended joint by joint, {figures['phases']} phases; "
        "max / p99 of the diagonal; mesh: per-bone blend"
        + (", joint: joint-space blend" if joint else "; joint-space blend: not in this bake (bake it again)")
        + "):"
    ]

    def cells(p, key):
        return "  ".join(
            f"w={w} {p[key][w]['max_rel_error']:.2e} / {p[key][w]['p99_rel_error']:.2e}" for w in ws
        )

    for p in figures["pairs"]:
        e = p["ends"]
        lines.append(
            f"    {p['a'][:12]:>12} → {p['b'][:12]:<12} mesh  {cells(p, 'weights')}  ends "
            f"{e['max_rel_error']:.2e} / {e['p99_rel_error']:.2e}"
        )
        if joint:
            e = p["joint_ends"]
            lines.append(
                f"    {'':>12}   {'':<12} joint {cells(p, 'joint')}  ends "
                f"{e['max_rel_error']:.2e} / {e['p99_rel_error']:.2e}"
            )
    if not figures["pairs"]:
        lines.append("    (no clips: nothing to cross-fade)")
    return lines
