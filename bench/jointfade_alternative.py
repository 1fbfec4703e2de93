"""The joint-space fade's alternative, measured in numpy: store each joint's local rotation,
translation and scale per frame (extra texels), blend those, compose, skin — against the derived
locals bonevat uses (L = G_parent⁻¹ · G from the bone texture, bonevat.decode.joint_pose_blend).

    python bench/jointfade_alternative.py [--assets Soldier,CesiumMan] [--mode lbs]

Both are measured as ``bonevat verify --crossfade`` measures the fade: against the rig blended
joint by joint (bonevat.verify_crossfade.blended_deltas), 12 phases, w ∈ {¼, ½, ¾}, max / p99 of
the diagonal over every vertex, skinned with the bake's own four quantised influences. The stored
locals are sampled at the bake's frame times, rounded to the bake's precision (float16 or
float32), interpolated between frames as a shader would (translation and scale lerped, rotation
nlerped on the short arc) and cross-faded (slerp, lerp); non-joint nodes keep their animation,
evaluated exactly (the most a stored-locals bake could do with them).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from bonevat.anim.pose import topological_order
from bonevat.anim.transforms import compose_trs, quat_normalize, slerp
from bonevat.bake import BakeOptions, bake
from bonevat.decode import SKINNERS, frame_position, joint_blend_texels, joint_skeleton, skin_matrices
from bonevat.output import write_bake
from bonevat.verify_crossfade import PHASES, WEIGHTS, _local_trs, blended_deltas

ASSETS = Path(__file__).resolve().parents[1] / "tests" / "assets"


def stored_local_deltas(character, tex, clip_index, clip, t, precision, needed):
    """(T, B, 4, 4) mesh-space deltas posed from stored locals at clip-local times t (T,): each
    needed node's local TRS sampled at the bake's frames, rounded, interpolated between frames."""
    rows = tex.clips[clip_index]
    frames = np.arange(rows.frames)
    seconds = frames / rows.rate if rows.rate > 0 else np.zeros(rows.frames)  # a one-frame clip: rate 0
    times = clip.start + np.minimum(seconds, clip.duration)
    trs = _local_trs(character.scene, clip, times, needed)
    store = np.float16 if precision == "half" else np.float32
    trs = {i: tuple(np.asarray(c, dtype=store).astype(np.float64) for c in v) for i, v in trs.items()}
    a, b, u = (np.asarray(x) for x in zip(*(frame_position(rows, ti, False) for ti in t), strict=True))
    out = {}
    for i, (tt, rr, ss) in trs.items():
        ra, rb = rr[a], rr[b]
        rb = np.where(np.sum(ra * rb, -1, keepdims=True) < 0, -rb, rb)
        out[i] = (
            tt[a] + (tt[b] - tt[a]) * u[:, None],
            quat_normalize(ra + (rb - ra) * u[:, None]),
            ss[a] + (ss[b] - ss[a]) * u[:, None],
        )
    return out


def compose(character, locals_a, locals_b, w, count):
    scene, sk = character.scene, character.skeleton
    world = np.empty((count, len(scene.nodes), 4, 4))
    for i in topological_order(scene):
        node = scene.nodes[i]
        if i in locals_a or i in locals_b:
            rest = (
                np.broadcast_to(node.translation, (count, 3)),
                np.broadcast_to(node.rotation, (count, 4)),
                np.broadcast_to(node.scale, (count, 3)),
            )
            (pa, ra, sa), (pb, rb, sb) = locals_a.get(i, rest), locals_b.get(i, rest)
            local = compose_trs(pa + (pb - pa) * w, slerp(ra, rb, np.full(count, w)), sa + (sb - sa) * w)
        else:
            local = np.broadcast_to(node.matrix, (count, 4, 4))
        world[:, i] = local if node.parent < 0 else world[:, node.parent] @ local
    return world[:, sk.nodes] @ sk.inverse_binds[None]


def figures(name: str, mode: str) -> list[dict]:
    from bonevat.combine import combine
    from bonevat.io.bake_reader import read_bake
    from bonevat.lod.authored import split_authored
    from bonevat.verify import _mesh_vertices
    from bonevat.verify_crossfade import crossfade_report  # noqa: F401  (the same setup as verify)

    src = ASSETS / f"{name}.glb"
    with tempfile.TemporaryDirectory() as tmp:
        files = read_bake(write_bake(bake(src, BakeOptions(mode=mode)), Path(tmp) / "b"))
        character, _ = split_authored(combine([src]), single_source=True)
        meshes = _mesh_vertices(files, character, 4)
    tex, meta = files.texture, files.meta
    clips = {c.name: c for c in character.scene.clips}
    names = [c["name"] for c in meta["clips"]]
    skeleton = joint_skeleton(meta)
    needed: set[int] = set()
    for i in (int(n) for n in character.skeleton.nodes):
        while i >= 0 and i not in needed:
            needed.add(i)
            i = character.scene.nodes[i].parent
    f = np.arange(PHASES) / PHASES
    todo = [(a, b, 0.0) for i, a in enumerate(names) for b in names[i + 1 :]] or [(n, n, 0.5) for n in names]
    rows = []
    for na, nb, offset in todo:
        ca, cb = names.index(na), names.index(nb)
        ta, tb = f * meta["clips"][ca]["duration"], ((f + offset) % 1.0) * meta["clips"][cb]["duration"]
        la = stored_local_deltas(character, tex, ca, clips[na], ta, meta["precision"], needed)
        lb = stored_local_deltas(character, tex, cb, clips[nb], tb, meta["precision"], needed)
        pa = np.stack([tex.pose(ca, t, loop=False) for t in ta])
        pb = np.stack([tex.pose(cb, t, loop=False) for t in tb])
        row = {"asset": name, "a": na, "b": nb}
        for w in WEIGHTS:
            ref = blended_deltas(character, clips[na], ta, clips[nb], tb, w)
            stored = compose(character, la, lb, w, len(ta))
            derived = joint_blend_texels(mode, skeleton, pa, pb, tex.pivots, w)
            rel = {"stored": [], "derived": []}
            for mv in meshes:
                want = skin_matrices(mv.positions64, mv.src_bones, mv.src_weights, ref)
                got_s = skin_matrices(mv.positions64, mv.bones, mv.weights32.astype(np.float64), stored)
                got_d, _ = SKINNERS[mode](mv.positions32, None, mv.bones, mv.weights32, derived, tex.pivots)
                d = max(mv.diagonal, 1e-30)
                rel["stored"].append((np.linalg.norm(got_s - want, axis=-1) / d).ravel())
                rel["derived"].append((np.linalg.norm(got_d.astype(np.float64) - want, axis=-1) / d).ravel())
            for k, parts in rel.items():
                r = np.concatenate(parts)
                row[f"{k} {w:g}"] = (float(r.max()), float(np.percentile(r, 99)))
        rows.append(row)
        print(row, flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", default="Soldier,CesiumMan")
    ap.add_argument("--mode", default="lbs")
    args = ap.parse_args()
    for name in args.assets.split(","):
        rows = figures(name, args.mode)
        for key in ("stored", "derived"):
            mx = max(r[f"{key} {w:g}"][0] for r in rows for w in WEIGHTS)
            p99 = max(r[f"{key} {w:g}"][1] for r in rows for w in WEIGHTS)
            print(f"{name} {args.mode} {key} locals: worst pair max {mx:.2e}, p99 {p99:.2e}")


if __name__ == "__main__":
    main()
