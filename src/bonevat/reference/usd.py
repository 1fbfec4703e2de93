"""UsdSkel as an independent reference: Pixar's own skinning of a USD character.

:func:`usd_positions` poses the Skeleton with each SkelAnimation through ``SkeletonQuery``
(``ComputeSkinningTransforms``: the animation's joint transforms, mapped onto the skeleton by
UsdSkel's AnimMapper, concatenated down the topology, times the inverse bind transforms) and skins
every baked mesh with ``SkinningQuery.ComputeSkinnedPoints`` (its geomBindTransform, its own
``skel:joints`` order, its influences), then takes the skeleton-space result to the world by the
Skeleton's local-to-world transform at the same time code, as ``UsdSkelBakeSkinning`` does
(bonevat bakes one transform of the Skeleton, its first time sample's: a Skeleton whose
transform moves differs, and verify says so). bonevat's own reading of the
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
    return usd_reference(source, requests)[0]


def usd_reference(
    source: str | Path, requests: list[tuple[str, list[float]]]
) -> tuple[dict[str, np.ndarray], dict[str, list[np.ndarray]]]:
    """:func:`usd_positions`, and by mesh name, for each request, (T,) bool: the times where USD's
    pose is one to compare with to float32 rounding (see :func:`_exact_scales`, :func:`_on_samples`)."""
    from bonevat.io.usd_open import contained_call
    from bonevat.io.usd_reader import check_source

    source = Path(source)
    check_source(source)
    requests = [[name, [float(t) for t in times]] for name, times in requests]
    got = contained_call(source, "bonevat.reference.usd:usd_reference_here", requests)
    if isinstance(got, str):
        raise UsdReferenceError(got)
    return got


def usd_reference_here(source: str | Path, requests):
    """:func:`usd_reference` in this process (the USD worker's side); a UsdReferenceError's text
    instead of the result."""
    from bonevat.io.usd_reader import read_usd_here, usd_diagnostics

    source = Path(source)
    scene = read_usd_here(source)
    with usd_diagnostics(source):
        try:
            return _positions(source, scene, requests)
        except UsdReferenceError as exc:
            return str(exc)


#: A scale USD interpolates is its file's values interpolated in float64 to this, relative to
#: max(1, |scale|): float32 rounding with room. A ``half3`` scale between two time samples that
#: differ (or hold a value other than 1) misses it by up to a float16 step, 2**-11 relative:
#: ``Usd_Lerp`` computes in the value's own type (pxr/usd/usd/interpolators.h, v24.08).
SCALE_EXACT = 1e-6


def _exact_scales(attr, codes: np.ndarray) -> np.ndarray:
    """(T,) bool: whether USD's value of the SkelAnimation's ``scales`` at each time code is its
    bracketing time samples interpolated exactly (to :data:`SCALE_EXACT`): always on a sample,
    and before the first or after the last (held); between samples where USD's rounding allows."""
    samples = np.array(attr.GetTimeSamples(), dtype=np.float64)
    ok = np.ones(len(codes), dtype=bool)
    for i, code in enumerate(codes):
        k = int(np.searchsorted(samples, code))
        if len(samples) < 2 or k == 0 or k == len(samples):
            continue
        lo, hi = samples[k - 1], samples[k]
        if min(code - lo, hi - code) <= 1e-9 * max(1.0, abs(code)):
            continue
        a, b = (np.array(attr.Get(c), dtype=np.float64) for c in (lo, hi))
        want = a + (code - lo) / (hi - lo) * (b - a)
        got = np.array(attr.Get(code), dtype=np.float64)
        ok[i] = np.abs(got - want).max(initial=0.0) <= SCALE_EXACT * max(1.0, np.abs(want).max(initial=0.0))
    return ok


def _placed(pxr, part, skinning, code: float) -> np.ndarray:
    """(P, 3) the rigid part's points in the world at ``code``: by its own local-to-world
    transform, or skinned by UsdSkel with its still Skeleton and taken to the world by that one's."""
    from bonevat.io.usd_reader import _gf

    Usd, UsdGeom = pxr.Usd, pxr.UsdGeom
    pts = UsdGeom.Mesh(part.prim).GetPointsAttr().Get(Usd.TimeCode.EarliestTime())
    time = Usd.TimeCode(float(code))
    world = _gf(UsdGeom.XformCache(time).GetLocalToWorldTransform(part.anchor))
    if skinning is not None:
        query, sq = skinning
        xforms = query.ComputeSkinningTransforms(time)
        if xforms is None or not sq.ComputeSkinnedPoints(xforms, pts, time):
            raise UsdReferenceError(f"UsdSkel could not skin {part.prim.GetPath()}")
    p = np.array(pts, dtype=np.float64).reshape(-1, 3)
    return p @ world[:3, :3].T + world[:3, 3]


def _on_samples(samples: list[float], codes: np.ndarray) -> np.ndarray:
    """(T,) bool: the codes at a time sample (or all, for fewer than two samples). Between two,
    USD interpolates each xformOp on its own (Euler angles linearly, for Blender's rotateXYZ),
    which bonevat's keys of the composed transform do not follow."""
    if len(samples) < 2:
        return np.ones(len(codes), dtype=bool)
    s = np.asarray(samples, dtype=np.float64)
    k = np.clip(np.searchsorted(s, codes), 1, len(s) - 1)
    near = np.minimum(np.abs(codes - s[k - 1]), np.abs(s[k] - codes))
    return (near <= 1e-9 * np.maximum(1.0, np.abs(codes))) | (codes <= s[0]) | (codes >= s[-1])


def _positions(source: Path, scene, requests) -> tuple[dict[str, np.ndarray], dict[str, list[np.ndarray]]]:
    from bonevat.io.usd_reader import _gf, find_binding, mesh_vertices, open_stage
    from bonevat.io.usd_rigid import rigid_parts, time_codes

    pxr, stage = open_stage(source)
    Usd, UsdGeom, UsdSkel = pxr.Usd, pxr.UsdGeom, pxr.UsdSkel
    binding = find_binding(pxr, stage, source)
    skel_prim = binding.skeleton.GetPrim()
    anims = {c.name: c for c in scene.clips}
    by_clip_prim = _animation_prims(pxr, stage, binding, [c.name for c in scene.clips])
    meshes = [sq for sq in binding.skinning if sq.GetPrim().IsA(UsdGeom.Mesh)]
    points = {sq.GetPrim().GetName(): mesh_vertices(pxr, sq, source).point for sq in meshes}
    tcps = float(stage.GetTimeCodesPerSecond())
    out: dict[str, list[np.ndarray]] = {sq.GetPrim().GetName(): [] for sq in meshes}
    # rigid parts (bonevat.io.usd_rigid): USD places an unskinned mesh by its local-to-world
    # transform, and UsdSkel skins one its still Skeleton binds, taken to the world by that one's
    baked = {m.name for m in scene.meshes}
    rigid = [p for p in rigid_parts(pxr, binding)[0] if p.prim.GetName() in baked]
    rigid = [p for p in rigid if p.prim.GetName() not in out]
    for part in rigid:
        points[part.prim.GetName()] = mesh_vertices(pxr, None, source, prim=part.prim).point
        out[part.prim.GetName()] = []
    still = {
        sq.GetPrim().GetPath(): (binding.cache.GetSkelQuery(skel), sq)
        for _root, skel, targets in binding.others
        for sq in targets
    }
    stage.SetEditTarget(stage.GetSessionLayer())
    rel = UsdSkel.BindingAPI.Apply(skel_prim).GetAnimationSourceRel()
    exact: dict[str, list[np.ndarray]] = {k: [] for k in out}
    for name, times in requests:
        if name not in anims:
            raise UsdReferenceError(f"{source} has no SkelAnimation named '{name}'")
        rel.SetTargets([by_clip_prim[name]])
        scales = UsdSkel.Animation(stage.GetPrimAtPath(by_clip_prim[name])).GetScalesAttr()
        codes = (anims[name].start + np.asarray(times, dtype=np.float64)) * tcps
        # between the Skeleton's own time samples USD interpolates its xformOps one by one
        skinned_exact = _exact_scales(scales, codes) & _on_samples(time_codes(pxr, skel_prim), codes)
        for sq in meshes:
            exact[sq.GetPrim().GetName()].append(skinned_exact)
        for part in rigid:
            key = part.prim.GetName()
            exact[key].append(_on_samples(time_codes(pxr, part.anchor), codes))
            for code in codes:
                out[key].append(_placed(pxr, part, still.get(part.prim.GetPath()), code)[points[key]])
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
            # the Skeleton's own transform at that time, as UsdSkelBakeSkinning takes it
            skel_world = _gf(UsdGeom.XformCache(code).GetLocalToWorldTransform(skel_prim))
            xforms = query.ComputeSkinningTransforms(code)
            if xforms is None or len(xforms) != len(query.GetJointOrder()):
                # UsdSkel fills the joints an animation leaves out from restTransforms only
                # (skeletonQuery.cpp, _ComputeJointLocalTransforms): it poses nothing without them
                why = "" if query.HasRestPose() else " (it has no restTransforms and the animation is sparse)"
                raise UsdReferenceError(f"{source}: UsdSkel cannot pose the Skeleton with '{name}'{why}")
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
    return {k: np.stack(v) if v else np.zeros((0, len(points[k]), 3)) for k, v in out.items()}, exact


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
    requests = [(clip.name, [float(t) for t in times]) for clip, times, _ in spec_frames]
    got, comparable = usd_reference(src, requests)
    offset, clips, worst, total, compared = 0, [], 0.0, 0, 0
    for r, (clip, times, refs) in enumerate(spec_frames):
        rows = []
        same = np.zeros(len(times), dtype=bool)
        for mv, ref in zip(meshes, refs, strict=True):
            if mv.name not in got:
                continue  # a mesh of another source
            here = comparable[mv.name][r]
            same |= here
            err = np.linalg.norm(got[mv.name][offset : offset + len(times)] - ref, axis=-1)[here]
            rel = float(err.max()) / max(mv.diagonal, 1e-30) if err.size else 0.0
            rows.append({"name": mv.name, "max_rel_error": rel})
            worst = max(worst, rel)
        offset += len(times)
        total += len(times)
        compared += int(same.sum())
        clips.append(
            {
                "name": clip.name,
                "times_compared": int(same.sum()),
                "times": len(times),
                "max_rel_error": max((r["max_rel_error"] for r in rows), default=0.0),
                "meshes": rows,
            }
        )
    return {
        "max_rel_error": worst,
        "tolerance": tolerance,
        "pass": worst <= tolerance,
        "times_compared": compared,
        "times": total,
        "clips": clips,
    }
