"""FBX and .blend sources, read through Blender and checked against Blender's own deformation.

The files are written here by Blender itself from the repository's glTF characters: its glTF
importer, then its FBX exporter (every action a take) or ``save_as_mainfile``. bonevat reads them
through Blender's FBX importer and glTF exporter (:mod:`bonevat.io.blender_reader`); the reference
is Blender importing the same file again and deforming it with its armature modifier at each time
(:mod:`bonevat.reference.blender_source`), which never passes through the exporter.

Where the two are compared: at Blender's own frames (``k / fps``) the exporter's samples are
Blender's pose exactly, so bonevat's float64 reference of what it read must agree with Blender's
to float32 rounding (verify's BLENDER_TOLERANCE, 1e-4 of the diagonal); the bake's decoded
positions must meet verify's budgets against Blender's at every baked frame.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import ASSETS, need_tool

from bonevat.cli import main
from bonevat.errors import InputError
from bonevat.reference.blender import blender_available

need_tool(blender_available(), "Blender's Python module (bpy)")

from bonevat.bake import bake  # noqa: E402
from bonevat.decode import evaluate, frame_times  # noqa: E402
from bonevat.io.bake_reader import read_bake  # noqa: E402
from bonevat.io.blender_reader import read_blender_source  # noqa: E402
from bonevat.output import write_bake  # noqa: E402
from bonevat.reference.blender import _match, spec_positions  # noqa: E402
from bonevat.reference.blender_source import blender_source_positions  # noqa: E402
from bonevat.verify import BLENDER_TOLERANCE, DEFAULT_TOLERANCE, P99_SHARE, verify  # noqa: E402

#: One Blender run writes every file the tests read. The glTF importer's options are those of
#: bonevat's Blender reference, which keep the glTF's bind pose (see reference/blender_worker.py).
WRITE_FILES = textwrap.dedent(
    """
    import sys, bpy
    from bonevat.reference.blender_worker import IMPORT_OPTIONS
    assets, out = sys.argv[1], sys.argv[2]

    def load(name):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.import_scene.gltf(filepath=f"{assets}/{name}.glb", **IMPORT_OPTIONS)

    for name in ("CesiumMan", "Soldier"):
        load(name)
        bpy.ops.export_scene.fbx(filepath=f"{out}/{name}.fbx", add_leaf_bones=False, bake_anim=True,
                                 bake_anim_use_all_actions=True, bake_anim_simplify_factor=0.0,
                                 object_types={"ARMATURE", "MESH"})
    load("Soldier")  # the body without animation, and the armature with its actions alone
    bpy.ops.export_scene.fbx(filepath=f"{out}/SoldierBody.fbx", add_leaf_bones=False, bake_anim=False,
                             object_types={"ARMATURE", "MESH"})
    bpy.ops.export_scene.fbx(filepath=f"{out}/SoldierMoves.fbx", add_leaf_bones=False, bake_anim=True,
                             bake_anim_use_all_actions=True, bake_anim_simplify_factor=0.0,
                             object_types={"ARMATURE"})
    load("CesiumMan")
    bpy.ops.wm.save_as_mainfile(filepath=f"{out}/CesiumMan.blend")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    bpy.ops.export_scene.fbx(filepath=f"{out}/cube.fbx")
    bpy.ops.wm.save_as_mainfile(filepath=f"{out}/cube.blend")
    """
)


@pytest.fixture(scope="module")
def blender_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("blender-sources")
    subprocess.run(
        [sys.executable, "-c", WRITE_FILES, str(ASSETS), str(out)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    return out


@pytest.fixture(scope="module")
def cesium_fbx_bake(blender_files):
    src = blender_files / "CesiumMan.fbx"
    result = bake(src)
    return src, result, write_bake(result, blender_files / "cesium-fbx-bake")


def test_fbx_bake_verifies_against_blenders_deformation(cesium_fbx_bake):
    _src, _result, folder = cesium_fbx_bake
    meta = read_bake(folder).meta
    assert [c["name"] for c in meta["clips"]] == ["Anim_0"]  # the take's name, importer prefix dropped
    record = meta["source"]
    assert record["format"] == "fbx" and record["file"] == "CesiumMan.fbx"
    # Blender's FBX exporter writes centimetres (UnitScaleFactor 100 → 0.01 m); its importer undoes it
    assert record["file_meters_per_unit"] == pytest.approx(0.01)
    assert record["meters_per_unit"] == 1.0 and record["up_axis"] == "Y"
    report = verify(folder, midpoints=False, reference="blender")
    assert report.blender["max_rel_error"] <= BLENDER_TOLERANCE, report.blender
    assert report.passed


def test_fbx_reading_matches_blender_at_its_frames_and_the_bake_meets_the_budgets(cesium_fbx_bake):
    """At Blender's frames the converted rig is Blender's pose; the bake decodes within budget."""
    src, result, folder = cesium_fbx_bake
    files = read_bake(folder)
    scene = result.character.scene
    clip = scene.clips[0]
    fps = scene.source_info["fps"]
    blender_times = list(np.arange(0, round(clip.duration * fps) + 1) / fps)
    baked_times = list(frame_times(files.texture.clips[0]))  # even, or in sections
    got = blender_source_positions(src, [(clip.name, blender_times + baked_times)])
    ((name, theirs),) = got.items()
    node = next(i for i, n in enumerate(scene.nodes) if n.name == name)
    ours = spec_positions(scene, node, clip, clip.start + np.array(blender_times))
    diag = float(np.linalg.norm(ours[0].max(axis=0) - ours[0].min(axis=0)))
    reading = np.linalg.norm(ours - theirs[: len(blender_times)], axis=-1).max() / diag
    assert reading <= BLENDER_TOLERANCE, reading
    err = (
        np.stack(
            [
                np.linalg.norm(evaluate(files, 0, t, loop=False)[0] - theirs[len(blender_times) + k], axis=1)
                for k, t in enumerate(baked_times)
            ]
        )
        / diag
    )
    assert err.max() <= DEFAULT_TOLERANCE and np.percentile(err, 99) <= DEFAULT_TOLERANCE * P99_SHARE


def test_fbx_of_a_scaled_armature_with_four_actions_matches_the_gltf(blender_files):
    """Soldier: a 0.01 armature scale, four actions. The FBX read through Blender and the glTF
    it was made from pose alike (vertices matched by position) at the glTF's keyframes."""
    from bonevat.io.gltf_reader import read_gltf

    fbx = read_blender_source(blender_files / "Soldier.fbx")
    gltf = read_gltf(ASSETS / "Soldier.glb")
    assert sorted(c.name for c in fbx.clips) == ["Idle", "Run", "TPose", "Walk"]
    clips_f = {c.name: c for c in fbx.clips}
    for clip_g in gltf.clips:
        clip_f = clips_f[clip_g.name]
        keys = np.unique(np.concatenate([c.times for c in clip_g.channels]))
        fps = fbx.source_info["fps"]
        # keys on Blender's frame grid: there both curves are the glTF's own values
        on_grid = keys[np.abs(keys * fps - np.round(keys * fps)) < 1e-4][:: max(1, len(keys) // 3)]
        for node_g in (i for i, n in enumerate(gltf.nodes) if n.skin is not None):
            name = gltf.nodes[node_g].name
            node_f = next(i for i, n in enumerate(fbx.nodes) if n.name == name and n.skin is not None)
            pos_g = spec_positions(gltf, node_g, clip_g, on_grid)
            pos_f = spec_positions(fbx, node_f, clip_f, clip_f.start + on_grid - clip_g.start)
            feats = lambda p: p.transpose(1, 0, 2).reshape(p.shape[1], -1)  # noqa: E731
            index = _match(feats(pos_g), np.ones(pos_g.shape[1], bool), feats(pos_f), 1e-3, name, "Soldier")
            diag = float(np.linalg.norm(pos_g[0].max(axis=0) - pos_g[0].min(axis=0)))
            gap = np.linalg.norm(pos_f[:, index] - pos_g, axis=-1).max() / diag
            assert gap <= BLENDER_TOLERANCE, (clip_g.name, name, gap)


def test_fbx_body_takes_its_clips_from_an_animation_only_fbx(blender_files, tmp_path):
    out = tmp_path / "bake"
    body, moves = blender_files / "SoldierBody.fbx", blender_files / "SoldierMoves.fbx"
    # 16-bit weights: Soldier's visor is over the p99 budget with 8-bit ones, in glTF as in FBX
    args = ["--weight-bits", "16", "--clips", "Run,TPose", "--fps", "10"]  # two clips keep it quick
    assert main(["bake", str(body), str(moves), "-o", str(out), *args]) == 0
    meta = read_bake(out).meta
    assert [c["name"] for c in meta["clips"]] == ["Run", "TPose"]
    assert [s["file"] for s in meta["sources"]] == ["SoldierBody.fbx", "SoldierMoves.fbx"]
    assert main(["verify", str(out), "--no-midpoints"]) == 0


def test_blend_file_bakes_and_verifies_against_blender(blender_files, tmp_path, capsys):
    src = blender_files / "CesiumMan.blend"
    assert main(["inspect", str(src)]) == 0
    assert "skeleton: 19 bones" in capsys.readouterr().out
    out = tmp_path / "bake"
    assert main(["bake", str(src), "-o", str(out)]) == 0
    meta = read_bake(out).meta
    assert meta["source"]["format"] == "blend"
    assert main(["verify", str(out), "--reference", "blender", "--no-midpoints"]) == 0


def _text(name, data):
    def make(folder, tmp_path):
        p = tmp_path / name
        p.write_bytes(data)
        return p

    return make


def _truncated(folder, tmp_path):
    data = (folder / "CesiumMan.fbx").read_bytes()
    p = tmp_path / "cut.fbx"
    p.write_bytes(data[: len(data) // 3])
    return p


BAD = {
    "not-fbx": (_text("junk.fbx", b"Kaydara FBX Binary  \x00" + b"\x00" * 40), "FBX"),
    "text-fbx": (_text("notes.fbx", b"hello"), "FBX"),
    "truncated-fbx": (_truncated, "FBX"),
    "no-armature-fbx": (lambda folder, tmp: folder / "cube.fbx", "no armature"),
    "no-armature-blend": (lambda folder, tmp: folder / "cube.blend", "no armature"),
    "not-blend": (_text("junk.blend", b"PK\x03\x04 not blender"), "not a .blend file"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_fbx_and_blend_exit_2_with_one_line_and_no_output(blender_files, tmp_path, capsys, case):
    make, pattern = BAD[case]
    src = make(blender_files, tmp_path)
    out = tmp_path / "out" / "bake"
    code = main(["bake", str(src), "-o", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1, err
    assert src.name in err[0] and pattern in err[0], err[0]
    assert not out.exists()


def test_without_bpy_one_line_names_the_extra(tmp_path, capsys, monkeypatch):
    import bonevat.reference.blender as blender

    src = tmp_path / "rig.fbx"
    src.write_bytes(b"Kaydara FBX Binary  \x00")
    monkeypatch.setattr(blender, "blender_available", lambda: False)
    with pytest.raises(InputError, match=r"pip install 'bonevat\[blender\]'"):
        read_blender_source(src)
    assert main(["bake", str(src), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'bonevat[blender]'" in err[0]
