"""Root motion in the cost table and in the preview: ``bonevat shader-stats`` measures
``bv_root_motion``; ``bonevat preview`` of a bake with extracted root motion walks each instance
along its clip's curve, loops included, as ``decode.evaluate_root_motion`` does."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT
from preview_probe import bake_texture, probe_inputs, probe_wgsl, run_probe
from test_preview import _gpu
from test_rootmotion import _root_tolerance, walker_rig

from bonevat.bake import BakeOptions, bake
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake

MODES = ("lbs", "matrix", "dqs")


@pytest.fixture(scope="module")
def walkers(tmp_path_factory):
    """Bakes of the 100 m walker: extracted (straight, and turning 0.3 rad/s so that the loops walk
    a circle), and kept in the bones."""
    root = tmp_path_factory.mktemp("rootpreview")
    out = {}
    for name, rig, rm in (
        ("extract", walker_rig(), "extract"),
        ("turn", walker_rig(turn=0.3), "extract"),
        ("keep", walker_rig(), "keep"),
    ):
        src = root / f"{name}.glb"
        src.write_bytes(rig.glb())
        out[name] = write_bake(bake(src, BakeOptions(root_motion=rm)), root / name)
    return out


# --- shader-stats -----------------------------------------------------------------------------------


def test_shader_stats_measure_bv_root_motion(walkers):
    """bv_root_motion fetches texel 0 of the root slot once per blended frame (2 interpolated, 1
    not) in every mode, the frame blend costs instructions, and docs/shader-stats.md holds the rows."""
    _gpu()
    from bonevat.shaders.stats import GLSL_ROOT_MAIN, HLSL_ROOT_MAIN, root_motion_stats

    assert "bv_root_motion(" in GLSL_ROOT_MAIN and "bv_root_motion(" in HLSL_ROOT_MAIN
    from bonevat.io.metadata import build_metadata

    src = walkers["extract"].parent / "extract.glb"
    opts = {m: BakeOptions(mode=m, root_motion="extract") for m in MODES}
    metas = {m: build_metadata(bake(src, o), {"texture": "", "meshes": ""}) for m, o in opts.items()}
    rows = root_motion_stats(metas)
    assert len(rows) == len(MODES) * 2 * 2
    committed = (ROOT / "docs" / "shader-stats.md").read_text()
    by = {(r["shader"], r["language"], r["interpolation"]): r for r in rows}
    for r in rows:
        assert r["shader"] == f"bonevat {r['shader'].split()[1]} root motion"
        assert r["fetches"] == (2 if r["interpolation"] else 1), r
        if r["interpolation"]:
            assert r["instructions"] > by[r["shader"], r["language"], False]["instructions"], r
        yes = "yes" if r["interpolation"] else "no"
        line = f"| {r['shader']} | {r['language']} | {yes} | {r['fetches']} |"
        assert line in committed, line
    keep = json.loads((walkers["keep"] / "bonevat.json").read_text())
    with pytest.raises(ValueError, match="no extracted root motion"):
        root_motion_stats({"lbs": keep})


# --- preview: walkers move across the ground --------------------------------------------------------

WALK_PROBE = probe_wgsl("preview_walk_world(v, view.params.x)")


def _probe(files, offset, playback, scene_time):
    """The preview's vs_walk vertex function for one instance at one scene time, on lavapipe."""
    from bonevat.render.preview import mesh_buffers, preview_wgsl

    inputs = probe_inputs(mesh_buffers(files), [offset, playback])
    wgsl = preview_wgsl(files.meta) + WALK_PROBE
    return run_probe(wgsl, inputs, scene_time=scene_time, texture=bake_texture(files))


@pytest.mark.parametrize("name", ["extract", "turn"])
def test_preview_walks_each_instance_as_the_decoder_moves_it(walkers, name):
    """vs_walk's positions for one instance, at scene times one to four loops (100 m each) into its
    clip, are decode.evaluate_root_motion's plus the instance offset. Tolerance: the preview's own
    (1e-5 of the diagonal, the in-place skin in float32 on both sides); the float32 curve against
    the decoder's (test_rootmotion's per-component bound, its yaw error turning points up to r from
    the axis); and the loops composed in float32 (the closed-form geometric series, its rotation,
    the composition and the final multiply-adds: 8 ulps of the largest world coordinate)."""
    _gpu()
    from bonevat.decode import evaluate, evaluate_root_motion
    from bonevat.render.preview import crowd, walks

    files = read_bake(walkers[name])
    meta = files.meta
    assert walks(meta)
    offsets, playback = crowd(meta, 4, seed=0)
    k = 3
    start, speed = float(playback[k, 1]), float(playback[k, 2])
    diag = max(item["diagonal"] for item in meta["meshes"]["items"])
    scene_times = np.array([0.4, 2.9, 7.3, 15.1])
    local = (scene_times - start) * speed
    tol_rm = _root_tolerance(files, 0, local)
    for t, lt in zip(scene_times, local, strict=True):
        got = _probe(files, offsets[k], playback[k], float(t))
        want, _ = evaluate_root_motion(files, 0, float(lt), loop=True)
        want = want + offsets[k, :3]
        still, _ = evaluate(files, 0, float(lt), loop=True)
        r = float(np.hypot(still[:, 0], still[:, 2]).max())
        world = float(np.abs(want).max())
        tol = 1e-5 * diag + np.hypot(tol_rm[0], tol_rm[1]) + tol_rm[2] * r
        tol += 8 * float(np.spacing(np.float32(world)))
        err = float(np.linalg.norm(got - want, axis=1).max())
        assert err <= tol, (name, t, err, tol)
        # and it walks: the instance is its loops' 100 m along, not in place
        assert np.linalg.norm(want - (still + offsets[k, :3]), axis=1).max() > 10.0 or lt < 0.5


def test_a_bake_without_extracted_root_motion_previews_as_before(walkers):
    """keep: the preview module is the library and preview.wgsl, byte for byte, and draws vs_main."""
    from importlib import resources

    from bonevat.render.preview import preview_wgsl, walks
    from bonevat.shaders import specialize

    meta = read_bake(walkers["keep"]).meta
    own = resources.files("bonevat.render").joinpath("preview.wgsl").read_text()
    assert not walks(meta)
    assert preview_wgsl(meta) == specialize("wgsl", meta) + "\n" + own
    assert "vs_walk" not in preview_wgsl(meta) and "vs_walk" in preview_wgsl(
        read_bake(walkers["extract"]).meta
    )


def test_preview_frames_the_walkers_where_they_walk(walkers, tmp_path):
    """The camera frames the walkers' origins at the first and the last frame (25 m/s: 50 m apart
    over 2 s), each instance moved by its own curve, the whole bounding sphere in view (they walk
    in depth, towards the camera); the command line writes the GIF. (The
    walker's strips are too thin to count pixels of at a test's image size.)"""
    _gpu()
    from bonevat.cli import main
    from bonevat.render.preview import crowd, look_at_crowd, walk_offsets

    files = read_bake(walkers["extract"])
    offsets, playback = crowd(files.meta, 4, seed=0)
    first, last = (walk_offsets(files, offsets, playback, t) for t in (0.0, 2.0))
    travel = np.linalg.norm(last[:, :3] - first[:, :3], axis=1)
    # 2 s at each instance's speed (0.8 to 1.2) of 25 m/s, give or take the sway's 5 cm
    np.testing.assert_allclose(travel, 2.0 * 25.0 * playback[:, 2], atol=0.2)
    view_proj = look_at_crowd(files.meta, np.concatenate([offsets, first, last]), 96 / 64, enclose=True)
    for pts in (first, last):
        clip = np.hstack([pts[:, :3], np.ones((len(pts), 1))]) @ view_proj.T
        ndc = clip[:, :3] / clip[:, 3:]
        assert np.all(np.abs(ndc[:, :2]) < 1.0) and np.all((ndc[:, 2] > 0) & (ndc[:, 2] < 1)), ndc
    # framing the offsets alone (the in-place crowd) loses the walkers that have walked on
    alone = look_at_crowd(files.meta, offsets, 96 / 64, enclose=True)
    clip = np.hstack([last[:, :3], np.ones((len(last), 1))]) @ alone.T
    assert np.any(np.abs(clip[:, :2] / clip[:, 3:]) > 1.0)
    out = tmp_path / "walk.gif"
    args = ["preview", str(walkers["extract"]), "-o", str(out), "--count", "4", "--size", "96x64"]
    assert main([*args, "--frames", "3", "--fps", "1"]) == 0 and out.exists()
