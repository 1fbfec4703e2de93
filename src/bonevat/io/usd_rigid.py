"""Meshes under the character's SkelRoot that its Skeleton does not skin but that move rigidly.

Blender's USD exporter (5.0) writes an object parented to a bone this way: a Mesh (below an Xform)
beside the Skeleton, the bone's motion sampled at every frame as xformOp time samples, and no
skinning, or, where the object has shape keys, skinning by a Skeleton of its own of one joint
whose SkelAnimation drives only blend shape weights. USD places the first by its local-to-world
transform at each time code; UsdSkel skins the second with its still Skeleton, a transform the
same for every point, taken to the world by that Skeleton's local-to-world transform.

Either is a *rigid part*: its points move as ``L2W(anchor, t) · C · p``, the anchor the mesh itself
(``C`` identity) or its Skeleton (``C`` the still skinning transform times the geomBindTransform).
bonevat bakes it as a root bone of its own whose transform is ``L2W(anchor, t) · C`` at each time
sample (keys in the clip of the bound SkelAnimation, interpolated as bonevat interpolates any
clip), the mesh bound to it with weight 1. Blend shapes
are not baked (the notes say so).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A still Skeleton's skinning transforms of the joints a mesh uses must agree to this (max abs
#: element, relative to max(1, the largest)) for the mesh to move rigidly: float32 rounding, room.
SAME_TRANSFORM = 1e-6


@dataclass
class RigidPart:
    """prim : the Mesh; anchor : the prim whose local-to-world transform moves it;
    constant : (4, 4) column-vector ``C``, applied to the points before the anchor's transform."""

    prim: object
    anchor: object
    constant: np.ndarray


def rigid_parts(pxr, binding) -> tuple[list[RigidPart], list[str]]:
    """The rigid parts under the binding's SkelRoot, in namespace order, and notes on the meshes
    and Skeletons there that are not (other skeletons' animation, blend shapes)."""
    UsdGeom, UsdSkel, Usd = pxr.UsdGeom, pxr.UsdSkel, pxr.Usd
    notes: list[str] = []
    bound = {sq.GetPrim().GetPath() for sq in binding.skinning}
    by_mesh: dict = {}
    for root, skeleton, targets in binding.others:
        query = binding.cache.GetSkelQuery(skeleton)
        still = _still_transform(pxr, query) if root == binding.skel_root else None
        for sq in targets:
            c = _rigid_constant(pxr, sq, still) if still is not None else None
            if c is None:
                notes.append(
                    f"mesh {sq.GetPrim().GetPath()} is skinned by Skeleton {skeleton.GetPath()}, "
                    "not the character's; not baked (bonevat bakes one skeleton per source)"
                )
                continue
            by_mesh[sq.GetPrim().GetPath()] = RigidPart(sq.GetPrim(), skeleton.GetPrim(), c)
            if sq.HasBlendShapes():
                notes.append(f"mesh {sq.GetPrim().GetPath()} has blend shapes, which are not baked")
    parts = []
    for prim in Usd.PrimRange(binding.skel_root):
        if not prim.IsA(UsdGeom.Mesh) or prim.GetPath() in bound:
            continue
        if prim.GetPath() in by_mesh:
            parts.append(by_mesh[prim.GetPath()])
        elif (
            not prim.HasAPI(UsdSkel.BindingAPI) or not UsdSkel.BindingAPI(prim).GetSkeletonRel().GetTargets()
        ):
            parts.append(RigidPart(prim, prim, np.eye(4)))
    return parts, notes


def _still_transform(pxr, query):
    """The skinning transforms (J, 4, 4) column vectors of a Skeleton whose SkelAnimation (if
    any) animates no joint, else None."""
    if not query:
        return None
    anim = query.GetAnimQuery()
    if anim and len(anim.GetJointOrder()):
        return None
    xf = query.ComputeSkinningTransforms(pxr.Usd.TimeCode.EarliestTime())
    if xf is None:
        return None
    return np.array(xf, dtype=np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)


def _rigid_constant(pxr, sq, still: np.ndarray) -> np.ndarray | None:
    """``C`` = S · G for a mesh whose joints all skin by the same S, else None."""
    influences = sq.ComputeJointInfluences(pxr.Usd.TimeCode.EarliestTime())
    if not influences:
        return None
    order = sq.GetJointMapper()
    idx = np.array(influences[0], dtype=np.int64)
    wts = np.array(influences[1], dtype=np.float64)
    if order is not None and not order.IsIdentity():
        return None  # a mesh's own skel:joints order: not the Blender case, left to the notes
    used = np.unique(idx[wts > 0])
    if len(used) == 0 or used.min() < 0 or used.max() >= len(still):
        return None
    s = still[used]
    if np.abs(s - s[0]).max() > SAME_TRANSFORM * max(1.0, float(np.abs(s).max())):
        return None
    g = np.array(sq.GetGeomBindTransform(), dtype=np.float64).reshape(4, 4).T
    return s[0] @ g


def time_codes(pxr, prim) -> list[float]:
    """Every time code at which an xformOp of ``prim`` or of an ancestor has a sample."""
    codes: set[float] = set()
    while prim and not prim.IsPseudoRoot():
        x = pxr.UsdGeom.Xformable(prim)
        if x:
            codes.update(x.GetTimeSamples())
        prim = prim.GetParent()
    return sorted(codes)


def part_transforms(pxr, part: RigidPart, codes) -> np.ndarray:
    """(T, 4, 4) column-vector ``L2W(anchor) · C`` at ``codes`` (at the earliest time, where time
    samples win over defaults, for an empty list: one matrix)."""
    Usd = pxr.Usd
    cache = pxr.UsdGeom.XformCache(Usd.TimeCode(codes[0]) if codes else Usd.TimeCode.EarliestTime())
    out = []
    for code in codes or [None]:
        if code is not None:
            cache.SetTime(Usd.TimeCode(code))
        world = np.array(cache.GetLocalToWorldTransform(part.anchor), dtype=np.float64).reshape(4, 4).T
        out.append(world @ part.constant)
    return np.stack(out)
