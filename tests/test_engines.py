"""Engine profiles on a real driver: each engine's import simulated (tests/engine_import), the shader
that engine consumes run on lavapipe as the engine would call it, and the result compared with the
decoder. Where an import keeps the data exact, within the shaders' 1e-5 of the diagonal; where it
quantises, within the bound derived from that quantisation; where a setting destroys the bake, a
failure this test proves."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import asset
from engine_import import godot, unity, unreal
from test_shaders import NORMAL_ABS, POSITION_REL, _gpu

from bonevat.bake import BakeOptions, bake
from bonevat.cli import main
from bonevat.decode import evaluate
from bonevat.engines import engine_names
from bonevat.io.bake_reader import _read_glb, read_bake
from bonevat.output import write_bake

MODES = ("lbs", "matrix", "dqs")
#: per-instance playback the engines pass (clip, start, speed, loop): start and speed not 0 and 1,
#: so the shader's bv_clip_time is exercised; the engine time is start + t / speed.
START, SPEED = 0.75, 1.25


@pytest.fixture(scope="module")
def cesium(tmp_path_factory):
    root = tmp_path_factory.mktemp("engine-bakes")
    return {m: write_bake(bake(asset("CesiumMan"), BakeOptions(mode=m)), root / m) for m in MODES}


def _compile(engine: str, folder) -> bytes | str:
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    shaders = folder / "shaders" / engine
    if engine == "unreal":
        body = (shaders / "BonevatSkin.custom.hlsl").read_text()
        code = unreal.kernel((shaders / "Bonevat.ush").read_text(), body)
        return compile_hlsl(code, "main")
    if engine == "unity":
        return compile_hlsl(unity.kernel((shaders / "Bonevat.hlsl").read_text()), "main")
    return compile_glsl(godot.kernel((shaders / "bonevat.gdshader").read_text()))


def _run(code, imported, clip: int, t: float, loop: bool, outputs: int, dt: float = 0.0) -> list[np.ndarray]:
    from bonevat.gpu.compute import run_compute

    v = imported.vertices
    count = len(v.position)
    one, zero = np.ones((count, 1), np.float32), np.zeros((count, 1), np.float32)
    inputs = [
        np.hstack([v.position, one]),
        np.hstack([v.normal, zero]),
        v.tangent,
        v.color,
        np.hstack([v.uv1, v.uv2]),
    ]
    time = START + t / SPEED
    uniform = np.array([time, count, dt, 0, clip, START, SPEED, float(loop)], np.float32).tobytes()
    return run_compute(
        code,
        "main",
        storage_in=[np.ascontiguousarray(a, np.float32) for a in inputs],
        storage_out=[((count, 4), np.float32)] * outputs,
        uniform=uniform,
        texture=imported.texture,
        workgroups=-(-count // 64),
    )


def _worst(files, code, imported, outputs: int = 3, normals: bool = True) -> tuple[float, float]:
    """Largest position error (relative to each mesh's diagonal) and normal error, in glTF space,
    over every clip at the start, inside, and past the end looping and clamped."""
    meta = files.meta
    diag = np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])
    worst_p = worst_n = 0.0
    for ci, clip in enumerate(meta["clips"]):
        d = clip["duration"]
        for t, loop in ((0.0, True), (0.37 * d, True), (1.3 * d + 0.01, True), (1.3 * d + 0.01, False)):
            got = _run(code, imported, ci, t, loop, outputs)
            want_p, want_n = evaluate(files, ci, t, loop=loop, normals=True)
            pos = imported.to_gltf(got[0][:, :3])
            worst_p = max(worst_p, _largest(np.linalg.norm(pos - want_p, axis=1) / diag))
            if normals:
                nrm = imported.directions_to_gltf(got[1][:, :3])
                has = np.linalg.norm(want_n, axis=1) > 0.5
                worst_n = max(worst_n, _largest(np.abs(nrm[has] - want_n[has])))
    return worst_p, worst_n


def _largest(err: np.ndarray) -> float:
    """The largest error, infinite where the GPU produced NaN or infinity."""
    return float(err.max()) if np.all(np.isfinite(err)) else float("inf")


def _unreal_glb(folder):
    return _read_glb(folder / "shaders" / "unreal" / f"{read_bake(folder).meta['name']}.glb")


@pytest.mark.parametrize("mode", MODES)
def test_unreal_custom_node_on_unreals_import_matches_the_decoder(cesium, mode):
    _gpu()
    files = read_bake(cesium[mode])
    imported = unreal.import_bake(files, glb_meshes=_unreal_glb(cesium[mode]))
    pos, nrm = _worst(files, _compile("unreal", cesium[mode]), imported, outputs=2)
    assert pos <= POSITION_REL and nrm <= NORMAL_ABS, (pos, nrm)


def test_unreal_needs_its_own_glb_and_an_hdr_texture(cesium):
    """The bake's own GLB through Unreal's sRGB colour build merges weights (183 of 256 bytes stay
    distinct): the positions move by far more than the bound, which is why the profile writes a
    pre-linearised copy. An 8-bit texture (VectorDisplacementmap) destroys the transforms, and so do
    lightmap UVs generated into channel 1."""
    _gpu()
    files = read_bake(cesium["lbs"])
    code = _compile("unreal", cesium["lbs"])
    plain, _ = _worst(files, code, unreal.import_bake(files), outputs=2, normals=False)
    assert plain > 100 * POSITION_REL, plain
    eight_bit = unreal.import_bake(files, _unreal_glb(cesium["lbs"]), compression="VectorDisplacementmap")
    assert _worst(files, code, eight_bit, outputs=2, normals=False)[0] > 0.01
    lightmap = unreal.import_bake(files, _unreal_glb(cesium["lbs"]), generate_lightmap_uvs=True)
    assert _worst(files, code, lightmap, outputs=2, normals=False)[0] > 0.01


def test_unreals_colour_build_returns_every_prelinearised_byte():
    """Every UNORM8 weight survives the pre-linearised copy: the sRGB encode of the UNORM16 value
    lands 0.023 of a byte from the intended byte at most (far inside the 0.5 - 0.28 margin that
    Unreal's table converter leaves), and the alpha index is untouched."""
    from bonevat.engines.unreal import prelinearized_colors

    b = np.repeat(np.arange(256, dtype=np.uint8)[:, None], 4, axis=1)
    got = unreal._vertex_color(prelinearized_colors(b))
    assert np.array_equal(np.round(got * 255.0), b.astype(np.float32))
    plain = unreal._vertex_color(b)
    assert len(np.unique(np.round(plain[:, 0] * 255.0))) < 256  # the bake's own bytes collide


@pytest.mark.parametrize("mode", MODES)
def test_unity_include_on_gltfasts_import_matches_the_decoder(cesium, mode):
    _gpu()
    files = read_bake(cesium[mode])
    pos, nrm = _worst(files, _compile("unity", cesium[mode]), unity.import_bake(files))
    assert pos <= POSITION_REL and nrm <= NORMAL_ABS, (pos, nrm)


def test_unity_without_the_profile_or_in_a_gamma_project_fails(cesium, tmp_path):
    """The same import read by the generic HLSL library (rows top-down, v as stored, glTF axes) is
    wrong; UnityGLTF in a Gamma colour-space project converts COLOR_0 and destroys the weights."""
    _gpu()
    files = read_bake(cesium["lbs"])
    generic = (cesium["lbs"] / "shaders" / "bonevat.hlsl").read_text()
    as_include = (
        "#define BV_TEXTURE_PARAMETER 1\n"
        + generic
        + "\nvoid BonevatSkin_float(UnityTexture2D b, float3 p, float3 n, float3 t, float4 c, float2 u1,"
        " float2 u2, float4 play, float time, out float3 sp, out float3 sn, out float3 st)\n"
        "{ bv_skin(b.tex, p, n, t, c, u1, u2, (int)(play.x + 0.5), bv_clip_time(time, play.y, play.z),"
        " play.w > 0.5, sp, sn, st); }\n"
    )
    from bonevat.gpu.spirv import compile_hlsl

    plain = compile_hlsl(unity.kernel(as_include), "main")
    assert _worst(files, plain, unity.import_bake(files), normals=False)[0] > 0.01
    gamma = unity.import_bake(files, gamma_colour_space_unitygltf=True)
    assert _worst(files, _compile("unity", cesium["lbs"]), gamma, normals=False)[0] > 100 * POSITION_REL


@pytest.mark.parametrize("mode", MODES)
def test_unity_motion_vector_entry_gives_the_previous_frames_vertex(cesium, mode):
    """BonevatSkinMotion_float on glTFast's import: the vertex at Time − DeltaTime is the decoder at
    clip time t − DeltaTime · speed, across the loop wrap (t < DeltaTime · speed) and clamped."""
    _gpu()
    from bonevat.decode import evaluate_motion
    from bonevat.gpu.spirv import compile_hlsl

    files = read_bake(cesium[mode])
    include = (cesium[mode] / "shaders" / "unity" / "Bonevat.hlsl").read_text()
    code = compile_hlsl(unity.kernel(include, motion=True), "main")
    imported = unity.import_bake(files)
    diag = np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in files.meta["meshes"]["items"]])
    delta = 1.0 / 60.0
    d = files.meta["clips"][0]["duration"]
    for t, loop in ((0.005, True), (0.005, False), (0.37 * d, True), (1.3 * d + 0.01, False)):
        pos, _, _, prev = _run(code, imported, 0, t, loop, outputs=4, dt=delta)
        want, want_prev = evaluate_motion(files, 0, t, delta * SPEED, loop=loop)
        for got, expected in ((pos, want), (prev, want_prev)):
            err = np.linalg.norm(imported.to_gltf(got[:, :3]) - expected, axis=1) / diag
            assert _largest(err) <= POSITION_REL, (t, loop, _largest(err))


def test_every_engines_import_keeps_w0s_low_bits(cesium):
    """w0's two low bits (bit 7 of the alpha byte, bit 10 of TEXCOORD_1.x) survive every profile's
    import: what each engine's vertex shader reads (Unreal: sRGB colour build of its pre-linearised
    copy, A as (int)(A · 255 + 0.5), half-float UVs; Unity: b / 255, float UVs with v flipped, which
    its shader undoes; Godot: RGBA8 truncation, and UV2 compressed to 16 bits within 0.0625)
    decodes, by the decoder's arithmetic, to the bake's own bones and low bits exactly, and its
    weights to the bake's within two float32 ulps (a byte / 255 formed in float64 and then rounded to
    float32 may differ from the float32 quotient by one ulp, summed into w3 once more). The bake
    uses every value of the low bits, so each bit is exercised."""
    from bonevat.decode import W0_LOW_STEP, influences_of, unpack_influences

    files = read_bake(cesium["lbs"])
    prims = [p for _, ps in files.meshes for p in ps]
    color = np.concatenate([p.color for p in prims])
    uv1 = np.concatenate([p.uv1 for p in prims])
    want_b, want_w = unpack_influences(color, uv1, None, "compact7")
    low = (color[:, 3].astype(np.int64) >> 7) + 2 * (uv1[:, 0].astype(np.int64) >> 10)
    assert set(np.unique(low)) == {0, 1, 2, 3}
    imports = {
        "unreal": (unreal.import_bake(files, glb_meshes=_unreal_glb(cesium["lbs"])), False),
        "unity": (unity.import_bake(files), True),
        "godot": (godot.import_bake(files), False),
        "godot, compressed": (godot.import_bake(files, compression=True), False),
    }
    for name, (imported, flipped) in imports.items():
        v = imported.in_source_order()  # Godot reorders vertices on import
        read_uv1 = v.uv1.copy()
        if flipped:  # Unity's shader undoes the import's v flip: uv1.y = 1 − uv1.y
            read_uv1[:, 1] = np.float32(1.0) - read_uv1[:, 1]
        got_b, got_w = influences_of(v.color, read_uv1, None, "compact7")
        assert np.array_equal(got_b, want_b), name
        moved = got_w[:, 0] - v.color[:, 0]
        assert np.array_equal(np.rint(moved / W0_LOW_STEP).astype(np.int64), low), name
        assert np.allclose(got_w, want_w, rtol=0, atol=2 * np.finfo(np.float32).eps), name


def test_every_profile_is_recorded_with_the_conventions_its_shader_uses(cesium):
    meta = json.loads((cesium["lbs"] / "bonevat.json").read_text())
    by_name = {e["name"]: e for e in meta["engines"]}
    assert tuple(by_name) == engine_names()
    for engine in by_name.values():
        for f in engine["files"]:
            assert (cesium["lbs"] / f).is_file(), f
    defines = {
        "unreal": "shaders/unreal/Bonevat.ush",
        "unity": "shaders/unity/Bonevat.hlsl",
        "godot": "shaders/godot/bonevat.gdshader",
    }
    for name, path in defines.items():
        text = (cesium["lbs"] / path).read_text()
        top = by_name[name]["row_origin"] == "top"
        assert f"#define BV_ROW_ORIGIN_TOP {int(top)}" in text, name
        flipped = by_name[name]["uv_v"] == "flipped"
        assert (f"#define BV_UV_FLIP_V {int(flipped)}" in text) or (not flipped and name == "godot"), name
    assert by_name["unreal"]["files"][-1].endswith("CesiumMan.glb")
    assert by_name["three"]["files"] == ["shaders/bonevat.glsl", "shaders/bonevat_three.js"]


def test_bake_refuses_in_one_line_what_a_named_engine_cannot_hold(tmp_path, capsys):
    out = tmp_path / "u16"
    args = ["bake", str(asset("CesiumMan")), "-o", str(out), "--weight-bits", "16"]
    assert main([*args, "--engine", "unreal"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "8-bit vertex colours" in err[0] and "CesiumMan.glb" in err[0], err
    assert not out.exists()
    assert main([*args, "--engine", "nosuch"]) == 2
    assert "unknown engine 'nosuch'" in capsys.readouterr().err
    assert main([*args, "--engine", "unity,three"]) == 0  # these keep 16-bit colours
    notes = capsys.readouterr().err
    assert "Unity import:" in notes and "Unreal" not in notes
    meta = json.loads((out / "bonevat.json").read_text())
    assert [e["name"] for e in meta["engines"]] == ["unity", "three"]
    assert not (out / "shaders" / "unreal").exists()


def test_a_default_bake_leaves_out_the_engines_that_cannot_hold_it(tmp_path, capsys):
    from bonevat.engines import check_engines
    from bonevat.errors import InputError

    assert main(["bake", str(asset("CesiumMan")), "-o", str(tmp_path / "b"), "--weight-bits", "16"]) == 0
    err = capsys.readouterr().err
    assert "no Unreal Engine shaders" in err and "no Godot shaders" in err
    meta = json.loads((tmp_path / "b" / "bonevat.json").read_text())
    refused = {e["name"] for e in meta["engines"] if e.get("refused")}
    assert refused == {"unreal", "godot"}
    # a skeleton over 128 bones needs TEXCOORD_2, which Unreal's glTF reader drops
    with pytest.raises(InputError, match="TEXCOORD_2"):
        check_engines(("unreal",), "wide11", 8, "lbs", "big.glb")
    notes = check_engines(("godot", "unity"), "wide11", 8, "lbs", "big.glb")
    assert notes and all(n.code == "engine-import" and not n.loss for n in notes)
    with pytest.raises(InputError, match="no engine profile"):
        check_engines(("unity",), "compact7", 8, "vertex", "big.glb")
