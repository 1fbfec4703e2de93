"""UsdSkel as an independent reference: Pixar's own skinning of a USD character.

:func:`usd_positions` poses the Skeleton with each SkelAnimation through ``SkeletonQuery``
(``ComputeSkinningTransforms``: the animation's joint transforms, mapped onto the skeleton by
UsdSkel's AnimMapper, concatenated down the topology, times the inverse bind transforms) and skins
every baked mesh with ``SkinningQuery.ComputeSkinnedPoints`` (its geomBindTransform, its own
``skel:joints`` order, its influences), then takes the skeleton-space result to the world by the
Skeleton's local-to-world transform, as ``UsdSkelBakeSkinning`` does. bonevat's own reading of the
stage enters only to name the meshes and to map USD points onto the render vertices that
face-varying primvars split them into (:func:`bonevat.io.usd_reader.mesh_vertices`).

A SkelAnimation the Skeleton does not bind is evaluated by binding it in the stage's session
layer (``skel:animationSource``), which leaves the file untouched.

UsdSkel computes in float32 (points, joint transforms as GfMatrix4d from float components, the
blend in float): it agrees with bonevat's float64 evaluation of the same stage to float32
rounding, so the comparison tolerance is that of Blender's reference
(:data:`bonevat.verify.BLENDER_TOLERANCE`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bonevat.errors import BonevatError, InputError


class UsdReferenceError(BonevatError):
    """UsdSkel could not produce the reference."""


def usd_available() -> bool:
    """Whether ``pxr`` (usd-core) is installed (without importing it)."""
    import importlib.util

    return importlib.util.find_spec("pxr") is not None


def usd_positions(source: str | Path, requests: list[tuple[str, list[float]]]) -> dict[str, np.ndarray]:
    """For each (clip_name, times) with times in seconds from the clip's start, UsdSkel's skinned
    world positions of every baked mesh, by mesh name: (T_total, V, 3) float64 in request order,
    V the mesh's render vertices in bonevat's order. Clip names are those bonevat's reader gives
    the SkelAnimations. Raises :class:`UsdReferenceError` (InputError for an unreadable file).
    UsdSkel runs in the confined USD worker (:mod:`bonevat.io.usd_open`)."""
    from bonevat.io.usd_open import contained_call
    from bonevat.io.usd_reader import check_source

    source = Path(source)
    check_source(source)
    requests = [[name, [float(t) for t in times]] for name, times in requests]
    got = contained_call(source, "bonevat.reference.usd:usd_positions_here", requests)
    if isinstance(got, str):
        raise UsdReferenceError(got)
    return got


def usd_positions_here(source: str | Path, requests) -> dict[str, np.ndarray] | str:
    """:func:`usd_positions` in this process (the USD worker's side); a UsdReferenceError's text
    instead of the positions."""
    from bonevat.io.usd_reader import read_usd_here, usd_diagnostics

    source = Path(source)
    scene = read_usd_here(source)
    with usd_diagnostics(source):
        try:
            return _positions(source, scene, requests)
        except UsdReferenceError as exc:
            return str(exc)


def _positions(source: Path, scene, requests) -> dict[str, np.ndarray]:
    from bonevat.io.usd_reader import _gf, find_binding, mesh_vertices, open_stage

    pxr, stage = open_stage(source)
    Usd, UsdGeom, UsdSkel = pxr.Usd, pxr.UsdGeom, pxr.UsdSkel
    binding = find_binding(pxr, stage, source)
    skel_prim = binding.skeleton.GetPrim()
    anims = {c.name: c for c in scene.clips}
    by_clip_prim = _animation_prims(pxr, stage, binding, [c.name for c in scene.clips])
    meshes = [sq for sq in binding.skinning if sq.GetPrim().IsA(UsdGeom.Mesh)]
    points = {sq.GetPrim().GetName(): mesh_vertices(pxr, sq, source).point for sq in meshes}
    tcps = float(stage.GetTimeCodesPerSecond())
    skel_world = _gf(UsdGeom.XformCache(Usd.TimeCode.Default()).GetLocalToWorldTransform(skel_prim))
    out: dict[str, list[np.ndarray]] = {sq.GetPrim().GetName(): [] for sq in meshes}
    stage.SetEditTarget(stage.GetSessionLayer())
    rel = UsdSkel.BindingAPI.Apply(skel_prim).GetAnimationSourceRel()
    for name, times in requests:
        if name not in anims:
            raise UsdReferenceError(f"{source} has no SkelAnimation named '{name}'")
        rel.SetTargets([by_clip_prim[name]])
        cache = UsdSkel.Cache()
        root = UsdSkel.Root(binding.skel_root)
        cache.Populate(root, Usd.TraverseInstanceProxies())
        query = cache.GetSkelQuery(binding.skeleton)
        skinning = {
            q.GetPrim().GetName(): q
            for b in cache.ComputeSkelBindings(root, Usd.TraverseInstanceProxies())
            if b.GetSkeleton().GetPrim() == skel_prim
            for q in b.GetSkinningTargets()
        }
        for t in times:
            code = Usd.TimeCode((anims[name].start + float(t)) * tcps)
            xforms = query.ComputeSkinningTransforms(code)
            if xforms is None:
                raise UsdReferenceError(f"{source}: UsdSkel cannot pose the Skeleton with '{name}'")
            for mesh_name, sq in skinning.items():
                if mesh_name not in out:
                    continue
                mesh = UsdGeom.Mesh(sq.GetPrim())
                pts = mesh.GetPointsAttr().Get(Usd.TimeCode.Default())
                if pts is None or len(pts) == 0:
                    pts = mesh.GetPointsAttr().Get(Usd.TimeCode.EarliestTime())
                if not sq.ComputeSkinnedPoints(xforms, pts, code):
                    raise UsdReferenceError(f"{source}: UsdSkel could not skin {sq.GetPrim().GetPath()}")
                p = np.array(pts, dtype=np.float64).reshape(-1, 3)
                world = p @ skel_world[:3, :3].T + skel_world[:3, 3]
                out[mesh_name].append(world[points[mesh_name]])
    stage.SetEditTarget(stage.GetRootLayer())
    return {k: np.stack(v) if v else np.zeros((0, len(points[k]), 3)) for k, v in out.items()}


def _animation_prims(pxr, stage, binding, names: list[str]) -> dict:
    """SdfPath of the SkelAnimation of each clip name, in the order the reader names them."""
    UsdSkel = pxr.UsdSkel
    bound = binding.skel_query.GetAnimQuery()
    prims = [bound.GetPrim()] if bound else []
    prims += [p for p in stage.Traverse() if p.IsA(UsdSkel.Animation) and (not bound or p != prims[0])]
    out, by_name = {}, {}
    for p in prims:
        by_name.setdefault(p.GetName(), p)
    for name in names:
        p = by_name.get(name) or stage.GetPrimAtPath(name)
        if not p:
            raise InputError(stage.GetRootLayer().identifier, f"has no SkelAnimation '{name}'")
        out[name] = p.GetPath()
    return out


def against_usd(src: Path, spec_frames, meshes, tolerance: float) -> dict:
    """bonevat's reference positions (per clip: clip, times, one (T, V, 3) array per mesh) against
    UsdSkel's at the same times: the largest distance relative to each mesh's diagonal. Only the
    USD's own clips and meshes are compared when the bake combined several sources."""
    from bonevat.io.sources import source_format

    if source_format(src) != "usd":
        raise InputError(src, "--reference usd needs a USD source", "use --reference spec or blender")
    if not usd_available():
        raise InputError("--reference usd", "needs Pixar's usd-core", "pip install 'bonevat[usd]'")
    from bonevat.io.usd_reader import read_usd

    own = {c.name for c in read_usd(src).clips}
    spec_frames = [f for f in spec_frames if f[0].name in own]  # clips of other sources: not UsdSkel's
    got = usd_positions(src, [(clip.name, [float(t) for t in times]) for clip, times, _ in spec_frames])
    offset, clips, worst, total = 0, [], 0.0, 0
    for clip, times, refs in spec_frames:
        rows = []
        for mv, ref in zip(meshes, refs, strict=True):
            if mv.name not in got:
                continue  # a mesh of another source
            err = np.linalg.norm(got[mv.name][offset : offset + len(times)] - ref, axis=-1)
            rel = float(err.max()) / max(mv.diagonal, 1e-30) if err.size else 0.0
            rows.append({"name": mv.name, "max_rel_error": rel})
            worst = max(worst, rel)
        offset += len(times)
        total += len(times)
        clips.append(
            {
                "name": clip.name,
                "times": len(times),
                "max_rel_error": max((r["max_rel_error"] for r in rows), default=0.0),
                "meshes": rows,
            }
        )
    return {
        "max_rel_error": worst,
        "tolerance": tolerance,
        "pass": worst <= tolerance,
        "times": total,
        "clips": clips,
    }
