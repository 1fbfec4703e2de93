"""USD files written by Blender's own USD exporter, baked and checked against UsdSkel.

One Blender run (a subprocess, as the FBX tests run theirs) imports the repository's glTF
characters with bonevat's Blender import options and writes each with ``bpy.ops.wm.usd_export``
(armatures and animation on): RiggedSimple and RobotExpressive as text, CesiumMan as crate,
Soldier turned Y up and scaled to centimetres by the exporter, and a rig authored in bpy with two
root bones, a bone with no keys, an armature object turned, scaled and moving, uniformly and
non-uniformly scaled bones, exported with matrix xformOps. Rigs authored with ``pxr`` cover what
Blender never writes: restTransforms missing, restTransforms equal to the bind transforms, a
one-joint Skeleton ahead of the character's, and matrices that are not affine.

What each comparison may differ by:

* bonevat's float64 evaluation of what it read against UsdSkel's skinning (``verify --reference
  usd``): UsdSkel composes float32 joint components and skins float32 points, so the two agree to
  float32 rounding, verify's BLENDER_TOLERANCE (1e-4 of the diagonal) with room;
* the bake's decoded positions against the same reference: verify's budgets (DEFAULT_TOLERANCE on
  the largest error, P99_SHARE of it on the p99, relative to the diagonal);
* UsdSkel's pose of Blender's stage against the glTF it came from, through the axes and units the
  exporter converted: Blender's armature deformation and the exporter's float32 samples, again
  float32 rounding (BLENDER_TOLERANCE) of the bounding box.

Between two time samples USD interpolates a ``half3`` scale (Blender writes its scales so) in half
precision (``Usd_Lerp`` computes in the value's own type; pxr/usd/usd/interpolators.h), so
UsdSkel's own pose there is off by up to 2**-11 of a scaled bone's reach, more than float32
rounding: the reference compares the times where USD's scales are the file's interpolated exactly
(every time of an animation whose scales stay 1), and the authored rig, whose bones scale, shows it.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import ASSETS, asset, need_tool

from bonevat.cli import main
from bonevat.reference.blender import blender_available

need_tool(blender_available(), "Blender's Python module (bpy)")
need_tool(importlib.util.find_spec("pxr") is not None, "Pixar's usd-core (pxr)")

from usd_rigs import author_usdskel  # noqa: E402

from bonevat.bake import BakeOptions, bake  # noqa: E402
from bonevat.io.usd_reader import read_usd  # noqa: E402
from bonevat.output import write_bake  # noqa: E402
from bonevat.reference.blender import spec_positions  # noqa: E402
from bonevat.reference.usd import usd_positions  # noqa: E402
from bonevat.verify import BLENDER_TOLERANCE, verify  # noqa: E402

#: One Blender run writes every stage the tests read.
WRITE_USD = textwrap.dedent(
    """
    import math, sys, bpy
    from bonevat.reference.blender_worker import IMPORT_OPTIONS
    assets, out = sys.argv[1], sys.argv[2]
    EXPORT = {"export_armatures": True, "export_animation": True}

    for name, file, options in (
        ("RiggedSimple", "RiggedSimple.usda", {}),
        ("CesiumMan", "CesiumMan.usdc", {}),
        ("RobotExpressive", "RobotExpressive.usda", {}),
        ("Soldier", "Soldier.usdc", {"convert_orientation": True, "export_global_up_selection": "Y",
                                     "export_global_forward_selection": "NEGATIVE_Z",
                                     "convert_scene_units": "CENTIMETERS"}),
    ):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.import_scene.gltf(filepath=f"{assets}/{name}.glb", **IMPORT_OPTIONS)
        assert "FINISHED" in bpy.ops.wm.usd_export(filepath=f"{out}/{file}", **EXPORT, **options)

    # Two root bones, a bone with no keys, a moving, turned and scaled armature object, a bone
    # scaled uniformly with a child below it and a leaf scaled non-uniformly.
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 0, 24
    arm = bpy.data.armatures.new("Rig")
    rig = bpy.data.objects.new("Rig", arm)
    scene.collection.objects.link(rig)
    rig.location, rig.rotation_euler, rig.scale = (0.3, -0.2, 0.1), (0.0, 0.0, 0.4), (0.5, 0.5, 0.5)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    for name, head, tail, parent in (
        ("hip", (0, 0, 0), (0, 0, 1), None),
        ("spine", (0, 0, 1), (0, 0, 2), "hip"),
        ("head", (0, 0, 2), (0, 0.3, 2.8), "spine"),
        ("arm", (1.5, 0, 0.5), (1.5, 0, 1.5), None),
        ("hand", (1.5, 0, 1.5), (1.5, 0, 2.5), "arm"),
    ):
        bone = arm.edit_bones.new(name)
        bone.head, bone.tail = head, tail
        if parent:
            bone.parent, bone.use_connect = arm.edit_bones[parent], True
    bpy.ops.object.mode_set(mode="OBJECT")
    verts, faces, groups = [], [], []

    def column(x0, z0, z1, names, rings=9, sides=6):
        base = len(verts)
        for k in range(rings):
            z = z0 + (z1 - z0) * k / (rings - 1)
            u = k / (rings - 1) * (len(names) - 1)
            i = min(int(u), len(names) - 2)
            for s in range(sides):
                a = 2 * math.pi * s / sides
                verts.append((x0 + 0.2 * math.cos(a), 0.2 * math.sin(a), z))
                groups.append({names[i]: 1 - (u - i), names[i + 1]: u - i})
        for k in range(rings - 1):
            for s in range(sides):
                a, b = base + k * sides + s, base + k * sides + (s + 1) % sides
                faces.append((a, b, b + sides, a + sides))

    column(0.0, 0.0, 2.8, ["hip", "spine", "head"])
    column(1.5, 0.5, 2.5, ["arm", "hand"])
    mesh = bpy.data.meshes.new("Body")
    mesh.from_pydata(verts, [], faces)
    body = bpy.data.objects.new("Body", mesh)
    scene.collection.objects.link(body)
    body.parent = rig
    for name in ("hip", "spine", "head", "arm", "hand"):
        body.vertex_groups.new(name=name)
    for i, g in enumerate(groups):
        for name, w in g.items():
            if w > 0:
                body.vertex_groups[name].add([i], w, "REPLACE")
    body.modifiers.new("Armature", "ARMATURE").object = rig
    pose = rig.pose.bones
    for frame, (x, angle, s, sx) in {0: (0.0, 0.0, 1.0, 1.0), 12: (0.4, 0.6, 1.3, 1.8),
                                     24: (0.1, -0.3, 0.8, 0.6)}.items():
        pose["hip"].location = (x, 0, 0)
        pose["hip"].keyframe_insert("location", frame=frame)
        pose["spine"].rotation_mode = pose["arm"].rotation_mode = "XYZ"
        pose["spine"].rotation_euler = (angle, 0, 0.5 * angle)
        pose["spine"].keyframe_insert("rotation_euler", frame=frame)
        pose["spine"].scale = (s, s, s)
        pose["spine"].keyframe_insert("scale", frame=frame)
        pose["arm"].rotation_euler = (0, angle, 0)
        pose["arm"].keyframe_insert("rotation_euler", frame=frame)
        pose["hand"].scale = (sx, 1.0, 1.0 / sx)
        pose["hand"].keyframe_insert("scale", frame=frame)
        rig.location, rig.rotation_euler = (0.3 + x, -0.2, 0.1 + 0.5 * x), (0.0, 0.0, 0.4 + angle)
        rig.keyframe_insert("location", frame=frame)  # the armature object moves too
        rig.keyframe_insert("rotation_euler", frame=frame)
    assert "FINISHED" in bpy.ops.wm.usd_export(filepath=f"{out}/layouts.usdc", **EXPORT,
                                               xform_op_mode="MAT")
    """
)

#: stage → bake options. Frames on the stages' time codes (24 per second), every other one for the
#: long clips, keep them quick; the authored rig takes the bake's own rate. RiggedSimple bends its
#: bones far enough apart that 8-bit weights alone reach the p99 budget (as its glTF does), so it
#: bakes 16-bit weights; the authored rig's non-uniformly scaled bone needs matrices (translation +
#: quaternion cannot hold it).
CASES = {
    "RiggedSimple.usda": {"weight_bits": 16, "fps": 12.0},
    "CesiumMan.usdc": {"fps": 24.0},
    "RobotExpressive.usda": {"fps": 12.0},
    "Soldier.usdc": {"fps": 12.0},
    "layouts.usdc": {"mode": "matrix"},
}


@pytest.fixture(scope="module")
def stages(tmp_path_factory):
    out = tmp_path_factory.mktemp("blender-usd")
    subprocess.run(
        [sys.executable, "-c", WRITE_USD, str(ASSETS), str(out)], check=True, capture_output=True, timeout=300
    )
    return out


@pytest.mark.parametrize("file", sorted(CASES))
def test_blender_usd_bakes_and_verifies_against_usdskel(stages, tmp_path, file):
    src = stages / file
    folder = write_bake(bake(src, BakeOptions(**CASES[file])), tmp_path / "bake")
    report = verify(folder, midpoints=False, reference="usd")
    assert report.usd["times"] == sum(c.frames for c in report.clips) > 0
    if file == "layouts.usdc":  # its bones scale: UsdSkel is compared on its time samples at least
        assert 0 in {c.node for c in read_usd(src).clips[0].channels}  # the Skeleton prim moves
        (clip,) = report.clips
        codes = np.arange(clip.frames) * 24.0 / clip.rate
        on_samples = int(np.count_nonzero(np.abs(codes - np.round(codes)) < 1e-9))
        assert on_samples <= report.usd["times_compared"] < report.usd["times"], (clip.rate, report.usd)
    else:
        assert report.usd["times_compared"] == report.usd["times"]
    assert report.usd["max_rel_error"] <= BLENDER_TOLERANCE, report.usd
    assert report.passed, report.overall()


#: glTF (x, y, z) in the stage's axes and units: Blender's glTF importer turns Y up into Z up
#: ((x, y, z) → (x, −z, y)); Soldier's export turns it back and writes centimetres.
AXES = {
    "CesiumMan.usdc": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "RobotExpressive.usda": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "Soldier.usdc": 100.0 * np.eye(3),
}


@pytest.mark.parametrize("file", sorted(AXES))
def test_usdskel_poses_blenders_stage_as_the_gltf_it_came_from(stages, file):
    """The stage's axes, units and its SkelRoot's transform (time samples only, in Blender's
    files) are read as UsdSkel reads them, and UsdSkel's pose is the original's: bounding boxes at
    the glTF's own times (Blender's frame k is glTF time k / 24, its code k), every mesh of the
    glTF in them: RobotExpressive's meshes parented to bones are rigid parts of the USD bake."""
    from bonevat.io.gltf_reader import read_gltf

    src = stages / file
    scene = read_usd(src)
    gltf = read_gltf(asset(file.split(".")[0]))
    (usd_clip,) = scene.clips
    clip = next(c for c in gltf.clips if c.name == usd_clip.name)
    times = np.array([usd_clip.start, 0.5 * (usd_clip.start + usd_clip.end), usd_clip.end])
    posed = usd_positions(src, [(usd_clip.name, list(times - usd_clip.start))])
    ours = np.concatenate(list(posed.values()), axis=1)
    theirs = np.concatenate(
        [spec_positions(gltf, i, clip, times) for i, n in enumerate(gltf.nodes) if n.mesh is not None], 1
    )
    theirs = theirs @ AXES[file].T
    diag = float(np.linalg.norm(theirs[0].max(axis=0) - theirs[0].min(axis=0)))
    for box in (np.min, np.max):
        gap = np.abs(box(ours, axis=1) - box(theirs, axis=1)).max() / diag
        assert gap <= BLENDER_TOLERANCE, (file, box.__name__, gap)
    record = scene.source_info
    assert record["time_codes_per_second"] == 24.0
    expect = ("Y", 0.01) if file == "Soldier.usdc" else ("Z", 1.0)
    assert (record["up_axis"], record["meters_per_unit"]) == pytest.approx(expect)


# --------------------------------------------------------------------------------------------
# Rigs authored with pxr: what Blender's exporter never writes


def _edited(tmp_path, name: str, edit, **author):
    """RiggedSimple authored as UsdSkel (:func:`usd_rigs.author_usdskel`), its Skeleton's
    attributes then changed by ``edit(skeleton, binds, rests)`` (Gf matrix lists)."""
    from pxr import Usd, UsdSkel

    full = author_usdskel(asset("RiggedSimple"), tmp_path / f"full-{name}", **author)
    stage = Usd.Stage.Open(str(full))
    skel = UsdSkel.Skeleton.Get(stage, "/Character/Skel")
    edit(skel, list(skel.GetBindTransformsAttr().Get()), list(skel.GetRestTransformsAttr().Get()))
    stage.Export(str(tmp_path / name))
    return tmp_path / name


def _no_rest(skel, binds, rests):
    skel.GetPrim().RemoveProperty("restTransforms")


def _rest_is_bind(skel, binds, rests):
    skel.GetRestTransformsAttr().Set(binds)


#: name → (edit, authoring options). Without restTransforms UsdSkel poses only an animation that
#: drives every joint (skeletonQuery.cpp, _ComputeJointLocalTransforms, refuses a sparse one), so
#: that rig animates all; restTransforms equal to the bind transforms (world matrices written as
#: local ones) leave the joint no animation drives where UsdSkel puts it.
PXR_RIGS = {
    "no-rest.usda": (_no_rest, {"unanimated_joint": None}),
    "rest-is-bind.usdc": (_rest_is_bind, {"unanimated_joint": -1}),
}


@pytest.mark.parametrize("name", sorted(PXR_RIGS))
def test_authored_rest_transforms_missing_or_equal_to_binds_verify(tmp_path, name):
    edit, author = PXR_RIGS[name]
    src = _edited(tmp_path, name, edit, **author)
    scene = read_usd(src)
    assert [c.name for c in scene.clips] == ["Walk", "Reverse"]  # two SkelAnimations, one bound
    if name == "no-rest.usda":
        assert any("no restTransforms" in n for n in scene.notes)
    folder = write_bake(bake(src, BakeOptions(weight_bits=16, fps=12.0)), tmp_path / "bake")
    report = verify(folder, midpoints=False, reference="usd")
    assert report.usd["max_rel_error"] <= BLENDER_TOLERANCE, report.usd
    assert report.passed, report.overall()


def test_without_rest_transforms_a_sparse_animation_bakes_but_usdskel_cannot_pose_it(tmp_path, capsys):
    """bonevat holds the joint no animation drives at the bind pose (and says so); UsdSkel poses
    nothing there, so ``verify --reference usd`` says why in one line and exits 2."""
    src = _edited(tmp_path, "sparse.usda", _no_rest, unanimated_joint=-1)
    out = tmp_path / "bake"
    assert main(["bake", str(src), "-o", str(out), "--fps", "12", "--weight-bits", "16"]) == 0
    assert "has no restTransforms" in capsys.readouterr().err
    assert main(["verify", str(out), "--reference", "usd", "--no-midpoints"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no restTransforms and the animation is sparse" in err[0], err


def _zero_rest(skel, binds, rests):
    from pxr import Gf

    rests[1] = Gf.Matrix4d(0.0)
    skel.GetRestTransformsAttr().Set(rests)


def _projective_bind(skel, binds, rests):
    from pxr import Gf

    m = Gf.Matrix4d(binds[2])
    m[0, 3] = 0.5  # row-vector storage: column 3 is the homogeneous one
    binds[2] = m
    skel.GetBindTransformsAttr().Set(binds)


@pytest.mark.parametrize(
    ("name", "edit", "what"),
    [
        ("zero-rest.usda", _zero_rest, "restTransforms of joint 'Root/Root_001' is not affine"),
        ("projective-bind.usda", _projective_bind, "bindTransforms of joint 'Root/Root_001/Root_002' is not"),
    ],
)
def test_a_joint_matrix_that_is_not_affine_exits_2_with_one_line(tmp_path, capsys, name, edit, what):
    src = _edited(tmp_path, name, edit)
    out = tmp_path / "out" / "bake"
    assert main(["bake", str(src), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and src.name in err[0] and what in err[0], err
    assert not out.exists()


def test_the_skeleton_skinning_most_points_is_baked(tmp_path):
    """A one-joint Skeleton skinning a triangle ahead of the character (Blender writes one beside
    every mesh whose shape keys it exports) is named in the notes; the character is baked."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

    src = author_usdskel(asset("RiggedSimple"), tmp_path / "rig.usda")
    stage = Usd.Stage.Open(str(src))
    UsdSkel.Root.Define(stage, "/Blink")
    skel = UsdSkel.Skeleton.Define(stage, "/Blink/Skel")
    skel.CreateJointsAttr(["joint1"])
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1)]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1)]))
    tri = UsdGeom.Mesh.Define(stage, "/Blink/Lid")
    tri.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0), Gf.Vec3f(1, 0, 0), Gf.Vec3f(0, 1, 0)]))
    tri.CreateFaceVertexCountsAttr([3])
    tri.CreateFaceVertexIndicesAttr([0, 1, 2])
    binding = UsdSkel.BindingAPI.Apply(tri.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    binding.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([0]))
    binding.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
    layer = stage.GetRootLayer()
    layer.rootPrimOrder = ["Blink", "Character"]  # the one-joint Skeleton comes first
    layer.Save()
    reopened = Usd.Stage.Open(str(src))
    first = next(p for p in reopened.Traverse() if p.IsA(UsdSkel.Root))
    assert first.GetPath() == Sdf.Path("/Blink")
    scene = read_usd(src)
    assert scene.source_info["skeleton"] == "/Character/Skel"
    assert any(n.startswith("Skeleton /Blink/Skel and its meshes are not baked") for n in scene.notes)


def test_meshes_parented_to_bones_are_rigid_parts(stages):
    """RobotExpressive's meshes parented to bones come out of Blender's exporter unskinned,
    moved by xformOp time samples (or skinned by a one-joint Skeleton of their own where they
    carry shape keys): each is a rigid part, so the USD bake holds every mesh the glTF has."""
    from bonevat.io.gltf_reader import read_gltf
    from bonevat.rig import build_character

    scene = read_usd(stages / "RobotExpressive.usda")
    gltf = read_gltf(asset("RobotExpressive"))
    character = build_character(scene)
    rigid = [m for m in character.meshes if m.rigid]
    glb_rigid = [n for n in gltf.nodes if n.mesh is not None and n.skin is None]
    assert len(character.meshes) == sum(n.mesh is not None for n in gltf.nodes)
    assert len(rigid) == len(glb_rigid)
    assert sum("has blend shapes, which are not baked" in n for n in scene.notes) == 3
    assert not any("not baked (bonevat bakes one skeleton" in n for n in scene.notes)
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(stages / "RobotExpressive.usda"))

    def moves(prim):  # any transform above the mesh with samples that vary
        while not prim.IsPseudoRoot():
            if UsdGeom.Xformable(prim) and UsdGeom.Xformable(prim).TransformMightBeTimeVarying():
                return True
            prim = prim.GetParent()
        return False

    keyed = {scene.nodes[c.node].name for c in scene.clips[0].channels}
    by_name = {p.GetName(): p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)}
    moving = [m.name for m in rigid if moves(by_name[m.name])]
    assert len(moving) > len(rigid) // 2
    assert all(name in keyed for name in moving)  # each joint of a part is named after its mesh


def test_a_mesh_beside_the_skeleton_bakes_rigidly_or_is_named(tmp_path):
    """Under the SkelRoot, an unskinned mesh placed by its own transform is a rigid part at that
    transform; one with no points is named in the notes and does not stop the bake."""
    from pxr import Gf, Usd, UsdGeom, Vt

    src = author_usdskel(asset("RiggedSimple"), tmp_path / "rig.usda")
    stage = Usd.Stage.Open(str(src))
    UsdGeom.Mesh.Define(stage, "/Character/Empty")
    UsdGeom.Xform.Define(stage, "/Character/Prop").AddTranslateOp().Set(Gf.Vec3d(1, 2, 3))
    prop = UsdGeom.Mesh.Define(stage, "/Character/Prop/Cube")
    prop.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0), Gf.Vec3f(1, 0, 0), Gf.Vec3f(0, 1, 0)]))
    prop.CreateFaceVertexCountsAttr([3])
    prop.CreateFaceVertexIndicesAttr([0, 1, 2])
    stage.GetRootLayer().Save()
    scene = read_usd(src)
    assert any("/Character/Empty" in n and "not baked" in n for n in scene.notes)
    from bonevat.rig import build_character

    (cube,) = [m for m in build_character(scene).meshes if m.rigid]
    assert scene.nodes[cube.node].name == "Cube"
    at = spec_positions(scene, cube.node, scene.clips[0], np.array([scene.clips[0].start]))
    np.testing.assert_allclose(at[0], [[1, 2, 3], [2, 2, 3], [1, 3, 3]], atol=1e-12)
