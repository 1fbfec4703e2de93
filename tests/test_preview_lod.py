"""`bonevat preview --lod`: the wgpu crowd drawn from a bake's mesh LODs, on lavapipe.

The preview's own vertex function on a LOD GLB's vertices against the decoder on that GLB; which
level each instance draws under ``--lod auto`` against the switch distances; and the rendered
image: one level for all, and a mixed crowd whose pixels change only where the instances given
another level stand."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from preview_probe import bake_texture, probe_inputs, run_probe
from test_preview import PROBE, _gpu

from bonevat.cli import main
from bonevat.decode import evaluate
from bonevat.io.bake_reader import read_bake

#: a small crowd, a small picture: lavapipe renders it in well under a second
OPTIONS = {"count": 9, "width": 192, "height": 128, "time": 0.4}


@pytest.fixture(scope="module")
def lod_demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("lods") / "demo"
    assert main(["demo", "-o", str(out), "--lods", "0.5,0.2"]) == 0
    return out


def _with_switch(folder, dest, distances, height=OPTIONS["height"], fov=40.0):
    """A copy of the bake whose metadata holds switch rows at ``distances`` (level → d) measured
    for a view ``height`` pixels tall with field of view ``fov`` (the loderr branch writes real
    ones; here the distances are chosen to split the crowd)."""
    shutil.copytree(folder, dest)
    meta = json.loads((dest / "bonevat.json").read_text())
    rows = [{"level": k, "influences": 4, "error": 0.0, "distance": d} for k, d in distances.items()]
    # rows with fewer influences are for shaders built with fewer: the preview skins with all 4
    rows += [{"level": k, "influences": 1, "error": 0.0, "distance": 0.0} for k in distances]
    meta["mesh_lods"]["switch"] = {"resolution": height, "fov_degrees": fov, "pixels": 1.0, "rows": rows}
    (dest / "bonevat.json").write_text(json.dumps(meta))
    return dest


def test_probe_vertices_of_a_lod_match_the_decoder_on_its_glb(lod_demo):
    """The preview's vertex function over LOD 2's vertex buffers (the LOD GLB, as the preview loads
    it) against the decoder skinning the same GLB with the one bone texture: float32 on both sides,
    the same arithmetic, within 1e-5 of the diagonal as for LOD 0 (tests/test_preview.py)."""
    _gpu()
    from bonevat.render.lods import lod_files
    from bonevat.render.preview import crowd, mesh_buffers, preview_wgsl

    files = read_bake(lod_demo)
    meta = files.meta
    lod = lod_files(files, 2)
    m = mesh_buffers(lod)
    count = len(m["position"])
    # the LOD's vertices, as the metadata counts them: fewer than LOD 0's
    assert count == sum(i["lods"][1]["vertices"] for i in meta["meshes"]["items"])
    assert count < len(mesh_buffers(files)["position"])
    offsets, playback = crowd(meta, 9, seed=0)
    k, scene_time = 4, 0.9
    inputs = probe_inputs(m, [offsets[k], playback[k]])
    got = run_probe(preview_wgsl(meta) + PROBE, inputs, scene_time=scene_time, texture=bake_texture(files))
    clip, start, speed = int(playback[k, 0]), float(playback[k, 1]), float(playback[k, 2])
    want, _ = evaluate(lod, clip, (scene_time - start) * speed, loop=True)
    want = want + offsets[k, :3]
    diag = max(item["diagonal"] for item in meta["meshes"]["items"])
    assert np.abs(got - want).max() / diag <= 1e-5


def test_switch_distances_rescale_to_the_preview_view():
    """d' = d · (H'/H) · tan(φ/2) / tan(φ'/2) (the metadata's contract): half the pixels tall,
    half the distance; a wider view, nearer by the tangents' ratio; only the full-influence rows."""
    from bonevat.engines.lod_switch import view_distances as switch_distances
    from bonevat.render.lods import pick_levels

    rows = [
        {"level": 1, "influences": 4, "distance": 10.0},
        {"level": 2, "influences": 4, "distance": 30.0},
        {"level": 1, "influences": 2, "distance": 99.0},
    ]
    meta = {"mesh_lods": {"switch": {"resolution": 1080, "fov_degrees": 60.0, "pixels": 1.0, "rows": rows}}}
    assert switch_distances(meta, 540, 60.0) == pytest.approx({1: 5.0, 2: 15.0})
    ratio = math.tan(math.radians(30)) / math.tan(math.radians(45))
    assert switch_distances(meta, 1080, 90.0) == pytest.approx({1: 10 * ratio, 2: 30 * ratio})
    got = pick_levels(np.array([0.0, 9.99, 10.0, 29.0, 30.0, 1e9]), {1: 10.0, 2: 30.0})
    assert got.tolist() == [0, 0, 1, 1, 2, 2]


def _distances(meta, offsets, eye):
    lo = np.min([c["bounds"]["min"] for c in meta["clips"]], axis=0)
    hi = np.max([c["bounds"]["max"] for c in meta["clips"]], axis=0)
    return np.linalg.norm(offsets[:, :3] + (lo + hi) / 2 - eye, axis=1)


def _footprint(view_proj, meta, offset, size):
    """Pixels (rows, cols) slices of the screen rectangle holding an instance's clip bounds, one
    pixel wider each way (rasterisation covers pixel centres inside the projected triangles)."""
    lo = np.min([c["bounds"]["min"] for c in meta["clips"]], axis=0)
    hi = np.max([c["bounds"]["max"] for c in meta["clips"]], axis=0)
    corners = np.array(
        [[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    corners[:, :3] += offset[:3]
    clip = corners @ view_proj.T
    ndc = clip[:, :2] / clip[:, 3:4]
    w, h = size
    xs = (ndc[:, 0] + 1) / 2 * w
    ys = (1 - ndc[:, 1]) / 2 * h
    return (
        slice(max(math.floor(ys.min()) - 1, 0), math.ceil(ys.max()) + 1),
        slice(max(math.floor(xs.min()) - 1, 0), math.ceil(xs.max()) + 1),
    )


def test_auto_draws_each_instance_at_its_level(lod_demo, tmp_path):
    """Switch distances splitting the crowd: the nearest instances draw LOD 0, the farthest LOD 2.
    Against the same crowd drawn all at LOD 0 and all at LOD 2, the auto image differs from the
    LOD-0 one only inside the far instances' screen rectangles and from the LOD-2 one only inside
    the near ones', and differs from each somewhere: each instance was drawn from its own level's
    GLB. Switch distances below every instance (above every one) give the LOD-2 (LOD-0) image
    exactly."""
    _gpu()
    from bonevat.render.lods import instance_levels
    from bonevat.render.preview import PreviewOptions, crowd, crowd_camera, render

    meta = read_bake(lod_demo).meta
    offsets, _ = crowd(meta, OPTIONS["count"], 0)
    size = (OPTIONS["width"], OPTIONS["height"])
    eye, view_proj = crowd_camera(meta, offsets, size[0] / size[1])
    dist = _distances(meta, offsets, eye)
    ranked = np.sort(dist)
    split = float(ranked[3] + ranked[4]) / 2  # 4 near instances, 5 far
    mixed = _with_switch(lod_demo, tmp_path / "mixed", {1: 1e9, 2: split})
    levels = instance_levels(read_bake(mixed).meta, offsets, eye, "auto", size[1], 40.0)
    assert levels.tolist() == np.where(dist >= split, 2, 0).tolist() and (levels == 0).sum() == 4

    def image(folder, lod):
        return render(folder, PreviewOptions(**OPTIONS, lod=lod))[0][..., :3].astype(int)

    lod0, lod2, auto = image(lod_demo, 0), image(lod_demo, 2), image(mixed, "auto")
    far = np.zeros(auto.shape[:2], bool)
    near = np.zeros(auto.shape[:2], bool)
    for i, level in enumerate(levels):
        (far if level == 2 else near)[_footprint(view_proj, meta, offsets[i], size)] = True
    changed0 = (auto != lod0).any(axis=2)
    changed2 = (auto != lod2).any(axis=2)
    assert changed0.any() and changed2.any()
    assert not (changed0 & ~far).any(), "pixels changed outside the LOD-2 instances"
    assert not (changed2 & ~near).any(), "pixels changed outside the LOD-0 instances"
    every = image(_with_switch(lod_demo, tmp_path / "all", {1: 1e9, 2: 0.0}), "auto")
    none = image(_with_switch(lod_demo, tmp_path / "none", {1: 1e9, 2: 1e9}), "auto")
    assert (every == lod2).all() and (none == lod0).all()


def test_preview_cli_lod_flag(lod_demo, tmp_path, capsys):
    """--lod K and --lod auto render; a level the bake lacks, auto without switch distances, a
    bad value, and --lod with --compare: one line, exit 2."""
    _gpu()
    from PIL import Image

    out = tmp_path / "lod.png"
    args = ["preview", str(lod_demo), "-o", str(out), "--count", "4", "--size", "96x64"]
    assert main([*args, "--lod", "1"]) == 0 and Image.open(out).size == (96, 64)
    capsys.readouterr()
    # a bake whose metadata lost its switch distances (one from before they were measured)
    unmeasured = tmp_path / "unmeasured"
    shutil.copytree(lod_demo, unmeasured)
    meta = json.loads((unmeasured / "bonevat.json").read_text())
    meta["mesh_lods"].pop("switch", None)
    (unmeasured / "bonevat.json").write_text(json.dumps(meta))
    for folder, bad, says in [
        (lod_demo, "3", "has no mesh LOD 3 (its levels are 0, 1, 2)"),
        (unmeasured, "auto", "has no mesh LOD switch distances"),
        (lod_demo, "-1", "is not a LOD level"),
        (lod_demo, "x", "is not a LOD level"),
    ]:
        assert main(["preview", str(folder), *args[2:], "--lod", bad]) == 2, bad
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err
    assert main([*args, "--lod", "auto"]) == 0  # the bake's own switch distances
    assert main([*args, "--lod", "1", "--compare"]) == 2
    assert "--lod does not combine with --compare" in capsys.readouterr().err
