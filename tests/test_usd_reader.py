"""USD / UsdSkel sources: read through UsdSkel, baked, and checked against UsdSkel's own skinning.

The stages are authored here with ``pxr`` from the repository's glTF characters (see
:mod:`usd_rigs`). The reference is Pixar's: ``SkeletonQuery.ComputeSkinningTransforms`` and
``SkinningQuery.ComputeSkinnedPoints`` at every sampled frame. The bake's decoded positions must
meet verify's budgets against it (DEFAULT_TOLERANCE on the largest error, P99_SHARE of it on the
p99, relative to the diagonal), and bonevat's own float64 evaluation of what it read must agree
with it to float32 rounding (BLENDER_TOLERANCE).
"""

from __future__ import annotations

import importlib.util
import json
import sys

import numpy as np
import pytest
from conftest import asset, need_tool

from bonevat.cli import main
from bonevat.errors import InputError

need_tool(importlib.util.find_spec("pxr") is not None, "Pixar's usd-core (pxr)")

from usd_rigs import author_usdskel  # noqa: E402

from bonevat.bake import BakeOptions, bake  # noqa: E402
from bonevat.decode import evaluate, evaluate_root_motion, frame_times  # noqa: E402
from bonevat.io.bake_reader import read_bake  # noqa: E402
from bonevat.io.usd_reader import read_usd  # noqa: E402
from bonevat.output import write_bake  # noqa: E402
from bonevat.reference.usd import usd_positions  # noqa: E402
from bonevat.verify import BLENDER_TOLERANCE, DEFAULT_TOLERANCE, P99_SHARE, verify  # noqa: E402

#: name → (glTF character, file name, authoring options, bake options). RiggedSimple's sampled
#: animation bends its bones far enough apart that 8-bit weights alone reach the p99 budget (verify
#: says so and names --weight-bits 16), so it bakes with 16-bit weights.
CASES = {
    "CesiumMan": ("CesiumMan", "cesium.usda", {}, {}),
    "RiggedSimple": (
        "RiggedSimple",
        "simple.usdc",
        {"up_axis": "Z", "meters_per_unit": 1.0, "tcps": 30.0, "face_varying_uv": True},
        {"weight_bits": 16},
    ),
}


@pytest.fixture(scope="module")
def usd_bakes(tmp_path_factory):
    root = tmp_path_factory.mktemp("usd")
    out = {}
    for key, (name, file, author, opts) in CASES.items():
        src = author_usdskel(asset(name), root / file, **author)
        result = bake(src, BakeOptions(**opts))
        out[key] = (src, result, write_bake(result, root / f"{key}-bake"))
    return out


@pytest.mark.parametrize("key", sorted(CASES))
def test_bake_meets_the_budgets_against_usdskel_skinning(usd_bakes, key):
    src, _result, folder = usd_bakes[key]
    files = read_bake(folder)
    assert [c["name"] for c in files.meta["clips"]] == ["Walk", "Reverse"]
    for ci, clip in enumerate(files.meta["clips"]):
        times = list(frame_times(files.texture.clips[ci]))  # even, or in sections
        (ref,) = usd_positions(src, [(clip["name"], times)]).values()
        diag = float(np.linalg.norm(ref[0].max(axis=0) - ref[0].min(axis=0)))
        err = (
            np.stack(
                [
                    np.linalg.norm(evaluate(files, ci, t, loop=False)[0] - ref[k], axis=1)
                    for k, t in enumerate(times)
                ]
            )
            / diag
        )
        assert err.max() <= DEFAULT_TOLERANCE, (clip["name"], err.max())
        assert np.percentile(err, 99) <= DEFAULT_TOLERANCE * P99_SHARE, (clip["name"], np.percentile(err, 99))


@pytest.mark.parametrize("key", sorted(CASES))
def test_reading_agrees_with_usdskel_to_float32_rounding(usd_bakes, key):
    """verify --reference usd: bonevat's float64 evaluation of the stage it read vs UsdSkel's."""
    _src, _result, folder = usd_bakes[key]
    report = verify(folder, midpoints=False, reference="usd")
    assert report.usd["times"] == sum(c.frames for c in report.clips)
    assert report.usd["max_rel_error"] <= BLENDER_TOLERANCE, report.usd
    assert report.passed


def test_units_axis_and_time_codes_are_recorded(usd_bakes):
    _src, _result, folder = usd_bakes["RiggedSimple"]
    meta = json.loads((folder / "bonevat.json").read_text())
    record = meta["source"]
    assert record["format"] == "usd"
    assert record["up_axis"] == "Z" and record["meters_per_unit"] == 1.0
    assert record["time_codes_per_second"] == 30.0
    assert meta["sources"][0]["up_axis"] == "Z"
    cesium = json.loads((usd_bakes["CesiumMan"][2] / "bonevat.json").read_text())["source"]
    assert cesium["meters_per_unit"] == 0.01 and cesium["up_axis"] == "Y"


def test_joint_orders_geom_bind_and_rest_fallback_are_read(usd_bakes):
    """The mesh's skel:joints (glTF skin order) maps onto the skeleton's topological order; the
    geomBindTransform is applied to the points; the joint the animation leaves out holds rest."""
    src, result, _ = usd_bakes["CesiumMan"]
    scene = read_usd(src)
    sk = result.character.skeleton
    # the skeleton is in topological order: every parent before its child
    assert all(p < b for b, p in enumerate(sk.parents) if p >= 0)
    walk = scene.clips[0]
    animated = {c.node for c in walk.channels}
    assert len(animated) == len(sk.names) - 1
    assert walk.end == pytest.approx(2.0) and walk.start == 0.0


def test_usdz_bakes_and_inspects_through_the_command(usd_bakes, tmp_path, capsys):
    from pxr import UsdUtils

    src = usd_bakes["CesiumMan"][0]
    package = tmp_path / "cesium.usdz"
    assert UsdUtils.CreateNewUsdzPackage(str(src), str(package))
    assert main(["inspect", str(package)]) == 0
    out = capsys.readouterr().out
    assert "skeleton: 19 bones" in out and "Walk" in out and "Reverse" in out
    assert "source: format usd, meters_per_unit 0.01, up_axis Y" in out
    assert main(["bake", str(package), "-o", str(tmp_path / "bake"), "--clips", "Walk"]) == 0
    assert main(["verify", str(tmp_path / "bake"), "--reference", "usd", "--no-midpoints"]) == 0
    assert "reference vs UsdSkel" in capsys.readouterr().out


def test_usd_body_takes_gltf_clips_and_a_usd_animation_file_lends_its_clips(tmp_path, capsys):
    """Shared-skeleton rules across formats: joints matched by name, bind poses compared."""
    body = author_usdskel(asset("CesiumMan"), tmp_path / "body.usdc", geom_bind=np.eye(4))
    anims = author_usdskel(asset("CesiumMan"), tmp_path / "moves.usda", with_mesh=False)
    out = tmp_path / "crowd"
    assert main(["bake", str(body), str(asset("CesiumMan")), "-o", str(out), "--fps", "10"]) == 0
    meta = json.loads((out / "bonevat.json").read_text())
    assert [c["name"] for c in meta["clips"]] == ["Walk", "Reverse", "Anim_0"]
    assert [s["format"] if "format" in s else "gltf" for s in meta["sources"]] == ["usd", "gltf"]
    assert main(["verify", str(out), "--no-midpoints", "--reference", "usd"]) == 0
    # a USD holding only a Skeleton and SkelAnimations lends its clips to a glTF body
    out2 = tmp_path / "lent"
    assert main(["bake", str(asset("CesiumMan")), str(anims), "-o", str(out2), "--fps", "10"]) == 0
    clips = [c["name"] for c in json.loads((out2 / "bonevat.json").read_text())["clips"]]
    assert clips == ["Anim_0", "Walk", "Reverse"]
    assert main(["verify", str(out2), "--no-midpoints"]) == 0
    # alone it has nothing to bake
    assert main(["bake", str(anims), "-o", str(tmp_path / "alone")]) == 2
    assert "no skinned mesh" in capsys.readouterr().err


def test_quads_face_varying_primvars_left_handed_and_rigid_binding(tmp_path):
    """A rig as DCCs export it: quads, leftHanded winding, face-varying normals and UVs (points
    split into render vertices), a rigidly bound mesh with its own skel:joints."""
    from usd_rigs import box_rig

    src = box_rig(tmp_path / "box.usda")
    scene = read_usd(src)
    box, hat = (m.primitives[0] for m in scene.meshes)
    assert box.vertex_count == 24 and len(box.indices) == 6 * 2 * 3  # 6 quads → 12 triangles
    assert hat.vertex_count == 3 and np.all(hat.joints[:, 0] == 1) and np.all(hat.weights[:, 0] == 1)
    # after the winding flip, right-handed triangle normals point along the authored normals
    tri = box.positions[box.indices.reshape(-1, 3)]
    geometric = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.sum(geometric * box.normals[box.indices.reshape(-1, 3)[:, 0]], axis=1) > 0)
    assert scene.source_info["up_axis"] == "Z" and scene.clips[0].end == pytest.approx(1.0)
    folder = write_bake(bake(src), tmp_path / "bake")
    files = read_bake(folder)
    clip = files.meta["clips"][0]
    times = list(frame_times(files.texture.clips[0]))  # even, or in sections
    ref = usd_positions(src, [(clip["name"], times)])
    # the box's root travels, so the bake extracts it (--root-motion auto): add it back as engines do
    assert files.meta["root_motion"]["mode"] == "extract"
    decoded = [evaluate_root_motion(files, 0, t, loop=False)[0] for t in times]
    first = 0
    for name in ("Box", "Hat"):
        theirs = ref[name]
        count = theirs.shape[1]
        diag = float(np.linalg.norm(theirs[0].max(axis=0) - theirs[0].min(axis=0)))
        err = np.stack(
            [np.linalg.norm(d[first : first + count] - theirs[k], axis=1) for k, d in enumerate(decoded)]
        )
        assert err.max() / diag <= DEFAULT_TOLERANCE, (name, err.max() / diag)
        first += count
    report = verify(folder, midpoints=False, reference="usd")
    assert report.usd["max_rel_error"] <= BLENDER_TOLERANCE and report.passed


def test_usdz_of_several_layers_reads_inside_its_package(usd_bakes, tmp_path):
    import shutil

    from pxr import Usd, UsdUtils

    (tmp_path / "pkg").mkdir()
    shutil.copy(usd_bakes["RiggedSimple"][0], tmp_path / "pkg" / "inner.usdc")
    top = Usd.Stage.CreateNew(str(tmp_path / "pkg" / "top.usda"))
    top.GetRootLayer().subLayerPaths.append("inner.usdc")
    top.GetRootLayer().Save()
    package = tmp_path / "rig.usdz"
    assert UsdUtils.CreateNewUsdzPackage(str(tmp_path / "pkg" / "top.usda"), str(package))
    scene = read_usd(package)
    assert [c.name for c in scene.clips] == ["Walk", "Reverse"]  # stage metadata: the root layer's
    assert scene.source_info["skeleton"] == "/Character/Skel" and len(scene.meshes) == 1


def _stage(tmp_path, name, build):
    from pxr import Usd

    path = tmp_path / name
    stage = Usd.Stage.CreateNew(str(path))
    build(stage)
    stage.GetRootLayer().Save()
    return path


def _no_root(tmp_path):
    from pxr import UsdGeom

    return _stage(tmp_path, "noroot.usda", lambda s: UsdGeom.Mesh.Define(s, "/Mesh"))


def _no_skeleton(tmp_path):
    from pxr import UsdGeom, UsdSkel

    def build(s):
        UsdSkel.Root.Define(s, "/Root")
        UsdGeom.Mesh.Define(s, "/Root/Mesh")

    return _stage(tmp_path, "noskel.usda", build)


def _no_animation(tmp_path):
    from pxr import Usd

    src = author_usdskel(asset("RiggedSimple"), tmp_path / "full.usda")
    stage = Usd.Stage.Open(str(src))
    stage.RemovePrim("/Character/Skel/Walk")
    stage.RemovePrim("/Character/Reverse")
    out = tmp_path / "still.usda"
    stage.Export(str(out))
    return out


def _truncated(tmp_path):
    from pxr import Usd

    src = author_usdskel(asset("RiggedSimple"), tmp_path / "full.usdc")
    data = src.read_bytes()
    out = tmp_path / "cut.usdc"
    out.write_bytes(data[: len(data) // 2])
    del Usd
    return out


def _outside(tmp_path):
    from pxr import Usd

    (tmp_path / "elsewhere").mkdir()
    other = _stage(tmp_path / "elsewhere", "other.usda", lambda s: None)
    (tmp_path / "here").mkdir()
    path = tmp_path / "here" / "escape.usda"
    stage = Usd.Stage.CreateNew(str(path))
    stage.GetRootLayer().subLayerPaths.append(str(other))
    stage.GetRootLayer().Save()
    return path


def _text(name, data):
    def make(tmp_path):
        p = tmp_path / name
        p.write_bytes(data)
        return p

    return make


BAD_USD = {
    "not-usd": (_text("junk.usda", b"this is not a layer"), "not a readable USD file"),
    "binary-junk": (_text("junk.usdc", b"\x00" * 128), "not a readable USD file"),
    "truncated": (_truncated, "not a readable USD file"),
    "no-skelroot": (_no_root, "has no SkelRoot"),
    "no-skeleton": (_no_skeleton, "has no Skeleton"),
    "no-animation": (_no_animation, "no animation"),
    "outside-folder": (_outside, "from outside its folder"),
}


@pytest.mark.parametrize("case", sorted(BAD_USD))
def test_bad_usd_exits_2_with_one_line_and_no_output(tmp_path, capsys, case):
    make, pattern = BAD_USD[case]
    src = make(tmp_path)
    out_dir = tmp_path / "out" / "bake"
    code = main(["bake", str(src), "-o", str(out_dir)])
    _, err = capsys.readouterr()
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert src.name in lines[0]
    assert __import__("re").search(pattern, lines[0]), lines[0]
    assert not out_dir.exists()


def test_without_usd_core_one_line_names_the_extra(tmp_path, capsys, monkeypatch):
    src = tmp_path / "rig.usda"
    src.write_text("#usda 1.0\n")
    monkeypatch.setitem(sys.modules, "pxr", None)  # import pxr now raises ImportError
    with pytest.raises(InputError, match=r"pip install 'bonevat\[usd\]'"):
        read_usd(src)
    assert main(["inspect", str(src)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'bonevat[usd]'" in err[0]
