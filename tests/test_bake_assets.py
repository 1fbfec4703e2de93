"""The shared assets bake, and what is written is what the source says."""

from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest
from conftest import ASSET_NAMES, validate_gltf

from bonevat.decode import BoneTexture, frame_times, skin_lbs, unpack_influences
from bonevat.encode.skin import strongest_influences
from bonevat.encode.texture import TextureLayout
from bonevat.io.bake_reader import clip_rows
from bonevat.io.exr import read_exr
from bonevat.io.gltf_accessors import read_accessor
from bonevat.io.gltf_reader import read_gltf
from bonevat.sample import sample_deltas
from bonevat.tolerances import DEFAULT, FLOAT_EPS, UNORM8_STEP


def _glb_arrays(path):
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()

    def view(i):
        bv = g.bufferViews[i]
        return blob[bv.byteOffset : bv.byteOffset + bv.byteLength], bv.byteStride

    out = []
    for mesh in g.meshes:
        prims = []
        for p in mesh.primitives:
            a = p.attributes
            raw_color = g.accessors[a.COLOR_0]
            assert raw_color.componentType == 5121 and raw_color.normalized
            color = np.rint(read_accessor(g, a.COLOR_0, view) * 255).astype(np.uint8)
            prims.append(
                {
                    "POSITION": read_accessor(g, a.POSITION, view),
                    "COLOR_0": color,
                    "TEXCOORD_1": read_accessor(g, a.TEXCOORD_1, view),
                }
            )
        out.append((mesh.name, prims))
    return g, out


def test_every_written_glb_passes_the_khronos_validator(baked_assets):
    reports = validate_gltf(*[out / f"{r.name}.glb" for r, out in baked_assets.values()])
    for rep in reports:
        assert rep["errors"] == 0, rep["messages"]


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_metadata_describes_the_files(baked_assets, name):
    result, out = baked_assets[name]
    meta = json.loads((out / "bonevat.json").read_text())
    assert meta["schema"] == "bonevat/2"
    image = read_exr(out / meta["texture"]["file"])
    assert image.shape == (meta["texture"]["height"], meta["texture"]["width"], 4)
    assert image.dtype == (np.float16 if meta["texture"]["format"] == "RGBA16F" else np.float32)
    np.testing.assert_array_equal(image, result.image)
    assert [b["name"] for b in meta["bones"]] == result.character.skeleton.names
    rows = sum(c["frames"] for c in meta["clips"]) + meta["texture"]["layout"]["first_frame_row"]
    assert rows == meta["texture"]["layout"]["rows"]
    for c in meta["clips"]:
        assert np.all(np.array(c["bounds"]["min"]) <= np.array(c["bounds"]["max"]))
    assert meta["source"]["sha256"] == result.character.scene.sha256


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_encoded_mesh_keeps_vertex_order_and_carries_the_strongest_four(baked_assets, name):
    result, out = baked_assets[name]
    _, meshes = _glb_arrays(out / f"{result.name}.glb")
    assert [m for m, _ in meshes] == [m.name for m in result.character.meshes]
    layout = result.influences.name
    for bound, (_, prims) in zip(result.character.meshes, meshes, strict=True):
        for bp, written in zip(bound.primitives, prims, strict=True):
            np.testing.assert_allclose(written["POSITION"], bp.positions, rtol=FLOAT_EPS, atol=1e-30)
            uv1 = written["TEXCOORD_1"].astype(np.float16).astype(np.float32)
            bones, weights = unpack_influences(written["COLOR_0"], uv1, None, layout)
            want_b, want_w, _ = strongest_influences(bp.bones, bp.weights)
            live = want_w > 0
            np.testing.assert_array_equal(bones[live], want_b[live])
            # largest-remainder rounding keeps every weight, the implied fourth too, within a step
            assert np.abs(weights - want_w).max() < UNORM8_STEP + 1e-6


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_decoder_reproduces_the_rig_at_sampled_frames(baked_assets, name):
    """Texture + GLB + metadata, decoded, against the source rig skinned in float64."""
    result, out = baked_assets[name]
    meta = json.loads((out / "bonevat.json").read_text())
    lay = meta["texture"]["layout"]
    tex = BoneTexture(
        read_exr(out / meta["texture"]["file"]).astype(np.float32),
        TextureLayout(meta["mode"], len(meta["bones"]), lay["rows"], lay["height"], lay["blocks"]),
        clip_rows(meta),
    )
    _, meshes = _glb_arrays(out / f"{result.name}.glb")
    ch = result.character
    scene = read_gltf(ch.scene.path)
    diag = max(m["diagonal"] for m in meta["meshes"]["items"])
    for ci, clip_meta in enumerate(meta["clips"]):
        clip = next(c for c in scene.clips if c.name == clip_meta["name"])
        frames = np.unique(np.linspace(0, clip_meta["frames"] - 1, 4).astype(int))
        # where the frames are: even at the clip's rate, or in its sections (clips[].sections)
        times = clip.start + frame_times(tex.clips[ci])[frames]
        deltas = sample_deltas(ch, clip, times)
        for fi, f in enumerate(frames):
            texels = tex.frame_texels(ci, int(f))
            for bound, (_, prims) in zip(ch.meshes, meshes, strict=True):
                for bp, written in zip(bound.primitives, prims, strict=True):
                    bones, w = unpack_influences(
                        written["COLOR_0"], written["TEXCOORD_1"], None, result.influences.name
                    )
                    gpu, _ = skin_lbs(
                        written["POSITION"].astype(np.float32), None, bones, w, texels, tex.pivots
                    )
                    exact = np.einsum(
                        "vk,vkij,vj->vi",
                        w.astype(np.float64),
                        deltas[fi][bones][..., :3, :],
                        np.c_[bp.positions, np.ones(len(bp.positions))],
                    )
                    err = np.linalg.norm(gpu - exact, axis=1).max() / diag
                    assert err <= DEFAULT.texture_drift_rel, (clip_meta["name"], int(f), bound.name, err)


def test_auto_precision_chooses_half_only_within_tolerance(baked_assets):
    from bonevat.bake import BakeOptions, bake

    for name, (result, _) in baked_assets.items():
        half = bake(result.character.scene.path, BakeOptions(precision="half"))
        over = [w for w in half.warnings if w.code == "precision-drift"]
        if result.precision == "half":
            assert not over, name
        else:
            # auto went to float32 exactly when a forced float16 bake reports drift over tolerance
            assert over and any(w.code == "precision-auto" for w in result.warnings), name
            assert result.texture_drift < half.texture_drift


def test_soldier_has_two_meshes_and_four_clips(baked_assets):
    result, _ = baked_assets["Soldier"]
    assert [m.name for m in result.meshes] == ["vanguard_Mesh", "vanguard_visor"]
    assert [c.name for c in result.clips] == ["Idle", "Run", "TPose", "Walk"]
    assert result.character.skeleton.count == 49


def test_robot_bakes_its_four_skins_and_rigid_parts_into_one_skeleton(baked_assets):
    result, _ = baked_assets["RobotExpressive"]
    assert result.character.skeleton.count == 43
    rigid = [m for m in result.meshes if m.rigid]
    assert len(rigid) == 15 and len(result.meshes) == 19
    assert len(result.clips) == len(read_gltf(result.character.scene.path).clips)
    assert any(w.code == "ignored" and "morph" in w.message for w in result.warnings)


def test_demo_and_wide_layout_glbs_pass_the_validator(tmp_path):
    from rigs import chain_rig

    from bonevat.bake import bake
    from bonevat.demo import creature_glb
    from bonevat.output import write_bake

    demo = tmp_path / "creature.glb"
    demo.write_bytes(creature_glb())
    wide = tmp_path / "wide.glb"
    wide.write_bytes(chain_rig(130, length=0.01)[0].glb())
    outs = []
    for src in (demo, wide):
        result = bake(src)
        outs.append(write_bake(result, tmp_path / src.stem) / f"{result.name}.glb")
    assert bake(wide).influences.name == "wide11"
    reports = validate_gltf(demo, *outs)
    for rep in reports:
        assert rep["errors"] == 0, rep["messages"]
    # the demo source and its bake are clean; the synthetic strip is a point list, not triangles
    assert reports[0]["warnings"] == reports[1]["warnings"] == 0, reports[:2]


def test_soldier_reports_the_uv_sets_it_drops(baked_assets):
    result, _ = baked_assets["Soldier"]
    w = next(x for x in result.warnings if x.code == "dropped-attributes")
    assert w.details["attributes"] == [f"TEXCOORD_{i}" for i in range(1, 7)]
