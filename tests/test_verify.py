"""verify and eval: the decoder against the rig, from the bake's files alone."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ASSET_NAMES, asset
from rigs import chain_rig

from bonevat.bake import BakeOptions, bake
from bonevat.cli import main
from bonevat.decode import BoneTexture, evaluate
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake
from bonevat.tolerances import HALF_EPS
from bonevat.verify import P99_SHARE, SOURCES, explain, verify

#: Float32 decoding of a float32 texture, with the weights it was baked with, reproduces the rig to
#: float32 rounding: a few ulps of the largest coordinate; 1e-5 of the diagonal bounds it for
#: every shared asset (the largest coordinate is within a few diagonals of the origin).
FLOAT32_REL = 1e-5


@pytest.fixture(scope="module")
def float_bakes(tmp_path_factory):
    root = tmp_path_factory.mktemp("float")
    # the decoder against the rig at the sampled frames: any grid will do, 30 fps is the cheapest
    options = BakeOptions(precision="float", fps=30.0)
    return {n: write_bake(bake(asset(n), options), root / n) for n in ASSET_NAMES}


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_without_quantisation_the_decoder_matches_the_rig_to_float32(float_bakes, name):
    report = verify(float_bakes[name], midpoints=False)
    for clip in report.clips:
        for m in clip.meshes:
            s = m.frames.sources
            # at the sampled frames interpolation is exact; fit and precision are float32 rounding
            assert s["interpolation"] <= FLOAT32_REL, (clip.name, m.name)
            assert s["precision"] <= FLOAT32_REL, (clip.name, m.name, s)
            assert s["transform_fit"] <= FLOAT32_REL, (clip.name, m.name, s)


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_default_bakes_meet_the_budget_or_name_the_source_over_it(baked_assets, name):
    _, out = baked_assets[name]
    report = verify(out, midpoints=False)
    lines = explain(report)
    for clip in report.clips:
        for m in clip.meshes:
            f = m.frames
            if f.max_rel_error > report.tolerance or f.p99_rel_error > report.tolerance * P99_SHARE:
                over = [s for s in SOURCES if f.sources[s] > report.tolerance * P99_SHARE]
                assert over, (clip.name, m.name, f)
                pair = f"{clip.name} / {m.name}"
                assert any(line.startswith(over[0]) and pair in line for line in lines), (pair, lines)


def test_verify_cli_json_and_exit_codes(baked_assets, capsys):
    _, out = baked_assets["CesiumMan"]
    assert main(["verify", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["pass"] is True
    for key in ("max_rel_error", "p99_rel_error", "clips"):
        assert key in d
    clip = d["clips"][0]
    assert {"max_rel_error", "p99_rel_error", "midpoints", "meshes"} <= set(clip)
    assert set(clip["meshes"][0]["sources"]) == set(SOURCES)
    assert len(clip["meshes"][0]["worst"]) == 5
    # an impossible tolerance fails with status 1
    assert main(["verify", str(out), "--tolerance", "1e-9", "--no-midpoints"]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_verify_refuses_a_changed_source_and_accepts_an_explicit_one(tmp_path, capsys):
    b, _ = chain_rig(3)
    src = tmp_path / "rig.glb"
    src.write_bytes(b.glb())
    out = write_bake(bake(src), tmp_path / "out")
    moved = tmp_path / "copy.glb"
    moved.write_bytes(src.read_bytes())
    src.write_bytes(src.read_bytes() + b"    ")  # a different file at the recorded path
    code = main(["verify", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "sha256 differs" in err
    assert main(["verify", str(out), "--source", str(moved)]) == 0


def test_eval_writes_what_the_decoder_computes(baked_assets, tmp_path, capsys):
    result, out = baked_assets["Soldier"]
    npy = tmp_path / "pos.npy"
    assert main(["eval", str(out), "--clip", "Run", "--time", "0.37", "-o", str(npy)]) == 0
    pos = np.load(npy)
    assert pos.shape == (sum(m.vertex_count for m in result.meshes), 3) and pos.dtype == np.float32
    files = read_bake(out)
    np.testing.assert_array_equal(pos, evaluate(files, files.clip_index("Run"), 0.37)[0])
    assert main(["eval", str(out), "--clip", "Run", "--time", "0.37", "-o", str(npy), "--normals"]) == 0
    both = np.load(npy)
    assert both.shape == (len(pos), 6)
    np.testing.assert_allclose(np.linalg.norm(both[:, 3:], axis=1), 1.0, atol=1e-5)
    # within a clip's range the result is the rig's, to the bake's verified accuracy
    report = verify(out, midpoints=True)
    run = next(c for c in report.clips if c.name == "Run")
    assert run.combined("midpoints")["max_rel_error"] < 0.05


def test_report_writes_html_and_plots(baked_assets, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    _, out = baked_assets["RiggedSimple"]
    code = main(["verify", str(out), "--report", str(tmp_path / "rep")])
    assert code == 0
    names = sorted(p.name for p in (tmp_path / "rep").iterdir())
    assert names == ["error_histogram.png", "error_per_frame.png", "index.html", "worst_frame.png"]
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "PASS" in page and "midpoint max (character)" in page


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_reference_agrees_with_blender_on_every_clip(baked_assets, name):
    from conftest import need_tool

    from bonevat.reference.blender import blender_available
    from bonevat.verify import BLENDER_TOLERANCE

    need_tool(blender_available(), "Blender's Python module (pip install bpy==5.0.1)")
    _, out = baked_assets[name]
    report = verify(out, midpoints=False, reference="blender")
    b = report.blender
    assert b["max_rel_error"] <= BLENDER_TOLERANCE, b
    assert {c["name"] for c in b["clips"]} == {c.name for c in report.clips}
    # every clip is compared at one frame at least (its keyframes, where both curves agree)
    assert all(c["times_compared"] >= 1 for c in b["clips"]), b["clips"]


def test_vertex_vat_baseline_is_decoded_and_verified_the_same_way(tmp_path, capsys):
    """--mode vertex: the classic per-vertex VAT, through the same decoder and the same verify."""
    from bonevat.bake import vertex_vat_bytes

    result = bake(asset("CesiumMan"), BakeOptions(mode="vertex", precision="half"))
    out = write_bake(result, tmp_path / "vat")
    verts, frames = result.meshes[0].vertex_count, result.clips[0].frames
    # one slot per vertex, 2 RGBA16F texels: the vertex-VAT formula plus the reserved first row
    assert result.texture_bytes == vertex_vat_bytes(verts, frames + 1)
    report = verify(out, midpoints=False)
    s = report.overall()["sources"]
    # the texels are the rig's own skinned result: nothing is fitted, weighted or dropped
    assert s["influences"] == s["weights"] == s["transform_fit"] == 0.0
    assert 0.0 < s["precision"] <= 1e-3  # float16 positions, about 2**-11 of the coordinates
    files = read_bake(out)
    pos, nrm = evaluate(files, 0, 0.5, normals=True)
    assert pos.shape == (verts, 3)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-3)
    assert main(["preview", str(out), "-o", str(tmp_path / "p.png")]) == 2
    assert "has no preview" in capsys.readouterr().err


#: A unit normal stored in float16 (the coarser precision) and renormalised: each component of
#: magnitude below 1 rounds by at most half a float16 step of [0.5, 1), HALF_EPS / 4, so the normal
#: turns by at most √3 · HALF_EPS / 4 radians.
VERTEX_VAT_NORMAL_DEG = float(np.degrees(np.sqrt(3.0) * HALF_EPS / 4))


def test_soldier_bakes_as_a_vertex_vat_at_the_default_size_and_meets_the_budget(tmp_path):
    """7434 vertices × 2 texels = 14868 texels a frame, wider than 8192: every frame spans two
    texture rows of 3717 vertices, and the decoder and verify read them back."""
    result = bake(asset("Soldier"), BakeOptions(mode="vertex"))
    lay = result.layout
    assert (lay.rows_per_frame, lay.slots_per_row, lay.blocks) == (2, 3717, 1)
    assert (lay.width, lay.height) == (7434, 2 * (1 + sum(c.frames for c in result.clips)))
    report = verify(write_bake(result, tmp_path / "vat"), midpoints=False)
    assert report.passed, report.to_dict()
    s = report.overall()["sources"]
    assert s["influences"] == s["weights"] == s["transform_fit"] == 0.0
    # the texels are the rig's own normals (the influences' normal transforms, blended)
    normal_deg = max(c.combined("frames")["normal_max_deg"] for c in report.clips)
    assert normal_deg <= VERTEX_VAT_NORMAL_DEG, normal_deg


def test_a_vertex_vat_over_a_small_max_size_holds_the_same_texels(tmp_path):
    """At --max-size 700 and --fps 30 Soldier's Walk (32 rows × 7434 vertices, 97% of the 700 × 350 vertex
    slots a 700² texture holds: a frame spans 1487 texture rows of 5 vertices, wrapped into 68
    column blocks): the same texels, decoded and verified the same way."""
    options = {"mode": "vertex", "clips": ("Walk",), "fps": 30.0}
    one = bake(asset("Soldier"), BakeOptions(**options))
    small = bake(asset("Soldier"), BakeOptions(max_size=700, **options))
    lay = small.layout
    assert lay.rows_per_frame > 1 and lay.blocks > 1 and max(lay.width, lay.height) <= 700
    t1, t2 = (BoneTexture(r.image, r.layout, []) for r in (one, small))
    for row in range(one.layout.rows):
        np.testing.assert_array_equal(t1.row_texels(row), t2.row_texels(row))
    out = write_bake(small, tmp_path / "small")
    files = read_bake(out)
    pos, _ = evaluate(files, 0, 0.42)
    want, _ = evaluate(read_bake(write_bake(one, tmp_path / "one")), 0, 0.42)
    np.testing.assert_array_equal(pos, want)
    assert verify(out, midpoints=False).passed


def test_sixteen_bit_weights_bring_soldier_within_the_budget(tmp_path):
    """Soldier's visor is over the p99 budget with UNORM8 weights (docs/accuracy.md); UNORM16
    vertex colours, where an engine keeps them, remove that source."""
    from conftest import validate_gltf

    out = write_bake(bake(asset("Soldier"), BakeOptions(weight_bits=16)), tmp_path / "soldier16")
    report = verify(out, midpoints=False)
    assert report.passed, report.to_dict()
    assert report.overall()["sources"]["weights"] < 1e-5
    assert validate_gltf(out / "Soldier.glb")[0]["errors"] == 0


def test_verify_of_an_lbs_bake_does_not_import_the_baking_modules(tmp_path):
    """``bonevat verify`` of an lbs bake reads the bake and the rig: the bake's pipeline
    (bonevat.bake and its stages, the mesh LOD generator) is imported by vertex bakes alone."""
    import subprocess
    import sys

    folder = write_bake(bake(asset("CesiumMan")), tmp_path / "cesium")
    code = (
        "import sys\nfrom bonevat.cli import main\n"
        f"status = main(['verify', {str(folder)!r}, '--json'])\n"
        "print(sorted(m for m in sys.modules if m in ('bonevat.bake', 'bonevat.stages.grids', "
        "'bonevat.lod.generate')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"
