"""``bonevat verify --crossfade``: the bake's cross-fade (per-bone blend of two clips' mesh-space
poses, :func:`bonevat.decode.pose_blend`) against the rig cross-faded joint by joint.

The reference blends every joint's LOCAL transform between the two clips' poses (slerp of the
rotation along the short arc, lerp of translation and scale), composes the hierarchy and skins
the mesh with the rig's own skinning (every source influence, float64), as an engine's animation
graph blends two states. The bake cannot do that: it holds mesh-space transforms only, so it
blends them bone by bone. Where a parent's rotation differs between the clips, the child's
blended mesh-space transform departs from the composed one; that departure, plus every error of
the bake itself, is what these figures measure. The ends (w = 0 and w = 1: each clip alone, the
figures ``bonevat verify`` reports) stand beside them, so the blend's own share can be read off.
"""

from __future__ import annotations

import numpy as np

from bonevat.anim.curves import evaluate
from bonevat.anim.pose import topological_order
from bonevat.anim.transforms import compose_trs, slerp
from bonevat.decode import SKINNERS, blend_poses, skin_matrices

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
        ends = []
        for w in (0.0, *weights, 1.0):
            deltas = blended_deltas(character, clips[na], ta, clips[nb], tb, w)
            texels = blend_poses(mode, poses_a, poses_b, w)
            rels = []
            for mv, mrow in zip(meshes, row["meshes"], strict=True):
                ref = skin_matrices(mv.positions64, mv.src_bones, mv.src_weights, deltas)
                got, _ = SKINNERS[mode](mv.positions32, None, mv.bones, mv.weights32, texels, pivots32)
                rel = np.linalg.norm(got.astype(np.float64) - ref, axis=-1) / max(mv.diagonal, 1e-30)
                rels.append(rel.ravel())
                if w in weights:
                    mrow[f"{w:g}"] = _rel_figures(rel)
            rel = np.concatenate(rels)
            if w in weights:
                row["weights"][f"{w:g}"] = _rel_figures(rel)
            else:
                ends.append(rel)
        row["ends"] = _rel_figures(np.concatenate(ends))
        pairs.append(row)
    return {"weights": list(weights), "phases": phases, "mode": mode, "pairs": pairs}


def crossfade_text(figures: dict) -> list[str]:
    """Lines of the verify table: per pair, max / p99 at each weight beside the ends."""
    ws = [f"{w:g}" for w in figures["weights"]]
    lines = [
        f"  cross-fades ({figures['mode']} per-bone blend vs the rig blended joint by joint, "
        f"{figures['phases']} phases; max / p99 of the diagonal):"
    ]
    for p in figures["pairs"]:
        cells = "  ".join(
            f"w={w} {p['weights'][w]['max_rel_error']:.2e} / {p['weights'][w]['p99_rel_error']:.2e}"
            for w in ws
        )
        e = p["ends"]
        lines.append(
            f"    {p['a'][:12]:>12} → {p['b'][:12]:<12} {cells}  ends {e['max_rel_error']:.2e} / "
            f"{e['p99_rel_error']:.2e}"
        )
    if not figures["pairs"]:
        lines.append("    (no clips: nothing to cross-fade)")
    return lines
