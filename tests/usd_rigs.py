"""UsdSkel characters for the tests, authored with ``pxr`` from the repository's glTF characters.

:func:`author_usdskel` writes a skinned glTF's first skin, mesh and clip as a SkelRoot with a
Skeleton, a Mesh and SkelAnimations, choosing what exercises the reader: the skeleton's joints in
topological order (UsdSkel requires it) while the mesh's own ``skel:joints`` keeps the glTF skin's
order, a non-identity geomBindTransform (the bind transforms compensate for it, so the pose is the
glTF one), an animation that names its joints in reverse and leaves one joint to the rest pose,
a second, time-reversed SkelAnimation that no skeleton binds, and chosen timeCodesPerSecond,
metersPerUnit and upAxis.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

import bonevat.anim.curves as curves
from bonevat.anim.transforms import compose_trs
from bonevat.io.gltf_reader import read_gltf

#: A similarity authored as the mesh's geomBindTransform (column vectors).
GEOM_BIND = compose_trs(
    np.array([0.3, -0.2, 0.1]), np.array([0.0, 0.0, np.sin(0.2), np.cos(0.2)]), np.full(3, 1.5)
)


def _ident(name: str) -> str:
    out = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return out if not out[0].isdigit() else f"_{out}"


def _row(m: np.ndarray):
    from pxr import Gf

    return Gf.Matrix4d(*np.asarray(m, dtype=np.float64).T.reshape(-1).tolist())


def author_usdskel(
    source: Path,
    out: Path,
    *,
    tcps: float = 24.0,
    meters_per_unit: float = 0.01,
    up_axis: str = "Y",
    face_varying_uv: bool = False,
    unanimated_joint: int | None = -1,
    geom_bind: np.ndarray = GEOM_BIND,
    with_mesh: bool = True,
) -> Path:
    """Write ``source`` (.glb) as a UsdSkel stage at ``out``; returns ``out``. ``with_mesh=False``
    writes the skeleton and its animations only."""
    from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt

    scene = read_gltf(source)
    skin = scene.skins[0]
    mesh_node = next(i for i, n in enumerate(scene.nodes) if n.skin == 0 and n.mesh is not None)
    prim = scene.meshes[scene.nodes[mesh_node].mesh].primitives[0]
    joint_nodes = [int(j) for j in skin.joints]
    joint_set = set(joint_nodes)

    # Joint paths from the joint hierarchy; the skeleton's order is topological.
    def joint_parent(n: int) -> int:
        p = scene.nodes[n].parent
        while p >= 0 and p not in joint_set:
            p = scene.nodes[p].parent
        return p

    paths: dict[int, str] = {}

    def joint_path(n: int) -> str:
        if n not in paths:
            p = joint_parent(n)
            leaf = _ident(scene.nodes[n].name)
            paths[n] = leaf if p < 0 else f"{joint_path(p)}/{leaf}"
        return paths[n]

    topo = sorted(joint_nodes, key=lambda n: joint_path(n).count("/"))
    root_parent = scene.nodes[topo[0]].parent
    from bonevat.anim.pose import rest_world_matrices

    rest_world = rest_world_matrices(scene)
    skel_world = rest_world[root_parent] if root_parent >= 0 else np.eye(4)

    stage = Usd.Stage.CreateNew(str(out))
    stage.SetTimeCodesPerSecond(tcps)
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    UsdGeom.SetStageUpAxis(stage, up_axis)
    root = UsdSkel.Root.Define(stage, "/Character")
    skel = UsdSkel.Skeleton.Define(stage, "/Character/Skel")
    UsdGeom.Xformable(skel).AddTransformOp().Set(_row(skel_world))
    skel.CreateJointsAttr([joint_path(n) for n in topo])
    ibm = {n: skin.inverse_binds[k] for k, n in enumerate(joint_nodes)}
    # bind_j = G · IBM_j⁻¹ in skeleton space, so that B_j⁻¹ · G = IBM_j: the glTF skinning.
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([_row(geom_bind @ np.linalg.inv(ibm[n])) for n in topo]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([_row(scene.nodes[n].matrix) for n in topo]))

    if with_mesh:
        mesh = UsdGeom.Mesh.Define(stage, "/Character/Body")
        mesh.CreatePointsAttr(
            Vt.Vec3fArray.FromNumpy(
                np.linalg.inv(geom_bind)[:3, :3].dot(prim.positions.T).T.astype(np.float32)
                + np.linalg.inv(geom_bind)[:3, 3].astype(np.float32)
            )
        )
        tris = prim.indices.reshape(-1, 3)
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(tris)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(tris.reshape(-1).astype(int).tolist()))
        if prim.normals is not None:
            n = prim.normals @ geom_bind[:3, :3]  # inverse transpose of G⁻¹'s linear part, up to scale
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(n.astype(np.float32)))
            mesh.SetNormalsInterpolation("vertex")
        if prim.uv0 is not None:
            st = np.stack([prim.uv0[:, 0], 1.0 - prim.uv0[:, 1]], axis=1).astype(np.float32)
            pv = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray)
            if face_varying_uv:
                pv.SetInterpolation("faceVarying")
                pv.Set(Vt.Vec2fArray.FromNumpy(st[tris.reshape(-1)]))
            else:
                pv.SetInterpolation("vertex")
                pv.Set(Vt.Vec2fArray.FromNumpy(st))
        binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
        binding.CreateJointsAttr([joint_path(n) for n in joint_nodes])  # the glTF skin's order
        width = prim.joints.shape[1]
        binding.CreateJointIndicesPrimvar(False, width).Set(
            Vt.IntArray(prim.joints.reshape(-1).astype(int).tolist())
        )
        binding.CreateJointWeightsPrimvar(False, width).Set(
            Vt.FloatArray(prim.weights.reshape(-1).astype(np.float32).tolist())
        )
        binding.CreateGeomBindTransformAttr(_row(geom_bind))

    clip = scene.clips[0]
    codes = np.arange(int(np.floor(clip.start * tcps)), int(np.ceil(clip.end * tcps)) + 1)
    times = np.clip(codes / tcps, clip.start, clip.end)
    animated = [n for n in reversed(topo)]
    if unanimated_joint is not None:
        animated.remove(topo[unanimated_joint])
    local = {}
    for n in animated:
        node = scene.nodes[n]
        trs = {"translation": node.translation, "rotation": node.rotation, "scale": node.scale}
        vals = {k: np.broadcast_to(v, (len(times), len(v))) for k, v in trs.items()}
        for ch in clip.channels:
            if ch.node == n:
                vals[ch.path] = curves.evaluate(ch, times)
        local[n] = vals

    def write_anim(path: str, reverse: bool) -> UsdSkel.Animation:
        anim = UsdSkel.Animation.Define(stage, path)
        anim.CreateJointsAttr([joint_path(n) for n in animated])
        t_attr, r_attr, s_attr = (
            anim.CreateTranslationsAttr(),
            anim.CreateRotationsAttr(),
            anim.CreateScalesAttr(),
        )
        from pxr import Gf

        for k, code in enumerate(codes):
            src = len(codes) - 1 - k if reverse else k
            t_attr.Set(
                Vt.Vec3fArray.FromNumpy(
                    np.stack([local[n]["translation"][src] for n in animated]).astype(np.float32)
                ),
                float(code),
            )
            quats = [local[n]["rotation"][src] / np.linalg.norm(local[n]["rotation"][src]) for n in animated]
            r_attr.Set(
                Vt.QuatfArray([Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2])) for q in quats]),
                float(code),
            )
            s_attr.Set(
                Vt.Vec3hArray.FromNumpy(
                    np.stack([local[n]["scale"][src] for n in animated]).astype(np.float16)
                ),
                float(code),
            )
        return anim

    walk = write_anim("/Character/Skel/Walk", reverse=False)
    write_anim("/Character/Reverse", reverse=True)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([walk.GetPath()])
    stage.SetStartTimeCode(float(codes[0]))
    stage.SetEndTimeCode(float(codes[-1]))
    stage.SetDefaultPrim(root.GetPrim())
    stage.GetRootLayer().Save()
    return out


def box_rig(out: Path) -> Path:
    """A small rig built directly in UsdSkel, the way DCC exports often are: a quad box wound
    ``leftHanded`` with face-varying normals and UVs, skinned by two joints (elementSize 2), and a
    rigidly bound "hat" (constant jointIndices), Z up, 24 time codes per second; one SkelAnimation
    bends the tip joint 90° about X while the root slides."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

    stage = Usd.Stage.CreateNew(str(out))
    stage.SetTimeCodesPerSecond(24.0)
    UsdGeom.SetStageUpAxis(stage, "Z")
    UsdSkel.Root.Define(stage, "/Rig")
    skel = UsdSkel.Skeleton.Define(stage, "/Rig/Skel")
    skel.CreateJointsAttr(["root", "root/tip"])
    bind = [Gf.Matrix4d(1), Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, 0, 1))]
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray(bind))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray(bind))

    x, y = np.meshgrid([-0.25, 0.25], [-0.25, 0.25], indexing="ij")
    levels = [np.stack([x.ravel(), y.ravel(), np.full(4, z)], axis=1) for z in (0.0, 2.0)]
    points = np.concatenate(levels)  # 0..3 at z=0, 4..7 at z=2: index = 4·k + 2·i + j
    # outward quads, listed clockwise seen from outside (leftHanded)
    quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    normals = [(0, 0, -1), (0, 0, 1), (-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0)]
    box = UsdGeom.Mesh.Define(stage, "/Rig/Box")
    box.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
    box.CreateFaceVertexCountsAttr([4] * 6)
    box.CreateFaceVertexIndicesAttr([int(i) for q in quads for i in q])
    box.CreateOrientationAttr("leftHanded")
    box.CreateNormalsAttr(Vt.Vec3fArray([Gf.Vec3f(*n) for n in normals for _ in range(4)]))
    box.SetNormalsInterpolation("faceVarying")
    st = UsdGeom.PrimvarsAPI(box).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, "faceVarying")
    st.Set(Vt.Vec2fArray([Gf.Vec2f(u, v) for _ in quads for u, v in ((0, 0), (1, 0), (1, 1), (0, 1))]))
    binding = UsdSkel.BindingAPI.Apply(box.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    w_tip = np.clip(points[:, 2] / 2.0, 0.0, 1.0)
    binding.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray([0, 1] * len(points)))
    binding.CreateJointWeightsPrimvar(False, 2).Set(
        Vt.FloatArray([float(v) for w in w_tip for v in (1.0 - w, w)])
    )

    hat = UsdGeom.Mesh.Define(stage, "/Rig/Hat")
    hat.CreatePointsAttr(
        Vt.Vec3fArray([Gf.Vec3f(-0.2, -0.2, 2.1), Gf.Vec3f(0.2, -0.2, 2.1), Gf.Vec3f(0, 0.3, 2.4)])
    )
    hat.CreateFaceVertexCountsAttr([3])
    hat.CreateFaceVertexIndicesAttr([0, 1, 2])
    hat_binding = UsdSkel.BindingAPI.Apply(hat.GetPrim())
    hat_binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    hat_binding.CreateJointsAttr(["root/tip"])  # its own joint order: index 0 is the tip
    hat_binding.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([0]))
    hat_binding.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))

    anim = UsdSkel.Animation.Define(stage, "/Rig/Bend")
    anim.CreateJointsAttr(["root", "root/tip"])
    t_attr, r_attr, s_attr = (
        anim.CreateTranslationsAttr(),
        anim.CreateRotationsAttr(),
        anim.CreateScalesAttr(),
    )
    for code in range(0, 25, 4):
        a = np.radians(90.0) * code / 24.0
        t_attr.Set(Vt.Vec3fArray([Gf.Vec3f(0.5 * code / 24.0, 0, 0), Gf.Vec3f(0, 0, 1)]), code)
        half = Gf.Quatf(float(np.cos(a / 2)), float(np.sin(a / 2)), 0.0, 0.0)
        r_attr.Set(Vt.QuatfArray([Gf.Quatf(1, 0, 0, 0), half]), code)
        s_attr.Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1), Gf.Vec3h(1, 1, 1)]), code)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    stage.GetRootLayer().Save()
    return out
