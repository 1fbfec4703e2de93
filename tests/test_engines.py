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
from rigs import axis_angle, strip_mesh
from test_shaders import NORMAL_ABS, POSITION_REL, _gpu

from bonevat.bake import BakeOptions, bake
from bonevat.cli import main
from bonevat.decode import evaluate
from bonevat.engines import engine_names
from bonevat.engines.unreal import LEGACY_SUFFIX, legacy_importer_colors
from bonevat.io.bake_reader import _read_glb, read_bake
from bonevat.io.gltf_builder import GltfBuilder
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


def _run(
    code, imported, clip: int, t: float, loop: bool, outputs: int, dt: float = 0.0, start=START, time=None
) -> list[np.ndarray]:
    """The engine's shader on lavapipe, its playback (clip, start, SPEED, loop) at engine time
    ``time`` (by default start + t / SPEED)."""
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
    time = start + t / SPEED if time is None else time
    playback = imported.playback(clip, start, SPEED, loop)  # as the engine delivers it
    uniform = np.concatenate([np.array([time, count, dt, 0], np.float32), playback]).tobytes()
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


def _legacy_copy(folder):
    """The meshes of the profile's copy of the GLB for the legacy glTF Importer."""
    name = read_bake(folder).meta["name"]
    return _read_glb(folder / "shaders" / "unreal" / f"{name}{LEGACY_SUFFIX}.glb")


#: the two importer generations as the profile serves them: (importer, Unreal version, which GLB)
UNREAL_IMPORTS = {
    "interchange 5.8": ("interchange", "5.8", "own"),
    "legacy 4.27": ("legacy", "4.27", "legacy copy"),
    "legacy 5.0": ("legacy", "5.0", "legacy copy"),
}


def _unreal_import(folder, which: str, glb: str | None = None, **settings):
    """The bake in ``folder`` through Unreal import ``which`` (a key of UNREAL_IMPORTS), fed the GLB
    the profile names for it, or ``glb`` ("own", "legacy copy") to feed the other one."""
    importer, version, profile_glb = UNREAL_IMPORTS[which]
    files = read_bake(folder)
    meshes = _legacy_copy(folder) if (glb or profile_glb) == "legacy copy" else None
    return unreal.import_bake(files, importer, version, glb_meshes=meshes, **settings)


@pytest.mark.parametrize("which", ["interchange 5.8", "legacy 4.27"])
@pytest.mark.parametrize("mode", MODES)
def test_unreal_custom_node_on_either_importer_matches_the_decoder(cesium, mode, which):
    """The profile on both importer generations: Interchange fed the bake's own GLB, the legacy
    plugin fed the legacy copy; the Custom node's result within the shaders' 1e-5 of the diagonal
    and the normals within 1e-4 (the vertex colours arrive as the bake's bytes exactly, so no
    colour loss enters the bound)."""
    _gpu()
    files = read_bake(cesium[mode])
    imported = _unreal_import(cesium[mode], which)
    pos, nrm = _worst(files, _compile("unreal", cesium[mode]), imported, outputs=2)
    assert pos <= POSITION_REL and nrm <= NORMAL_ABS, (pos, nrm)


def test_unreal_fails_on_the_wrong_glb_an_8_bit_texture_or_lightmap_uvs(cesium):
    """Each importer fed the other's GLB merges weight bytes (183 of 256 stay distinct) and moves
    the skin by far more than the bound: Interchange decodes the legacy copy's pre-linearised
    colours a second time, the legacy plugin sRGB-encodes the bake's own bytes. An 8-bit texture
    (VectorDisplacementmap) destroys the transforms, and so do lightmap UVs generated into UV
    channel 1."""
    _gpu()
    files = read_bake(cesium["lbs"])
    code = _compile("unreal", cesium["lbs"])
    for which, wrong in (("interchange 5.8", "legacy copy"), ("legacy 4.27", "own"), ("legacy 5.0", "own")):
        imported = _unreal_import(cesium["lbs"], which, glb=wrong)
        pos, _ = _worst(files, code, imported, outputs=2, normals=False)
        assert pos > 100 * POSITION_REL, (which, wrong, pos)
    eight_bit = _unreal_import(cesium["lbs"], "interchange 5.8", compression="VectorDisplacementmap")
    assert _worst(files, code, eight_bit, outputs=2, normals=False)[0] > 0.01
    lightmap = _unreal_import(cesium["lbs"], "interchange 5.8", generate_lightmap_uvs=True)
    assert _worst(files, code, lightmap, outputs=2, normals=False)[0] > 0.01


def _nudged(x: np.ndarray, ulps: int) -> np.ndarray:
    """Positive float32 values moved by ``ulps`` units in the last place (their bits are monotonic)."""
    return (np.asarray(x, np.float32).view(np.int32) + np.int32(ulps)).view(np.float32)


def test_unreals_colour_build_returns_every_byte_on_both_importers():
    """All 256 UNORM8 bytes, through each importer as its source computes (tests/engine_import/
    unreal.py): Interchange's SRGBToLinear then Unreal 5's table converter returns every byte of
    the bake's own GLB; the legacy copy's UNORM16 values come back as their bytes through Unreal
    4's floor(255.999 · sRGB) and Unreal 5's table alike; the alpha is kept everywhere. Each
    value lies more than 16384 float32 ulps inside its bucket (moved by ±16384 ulps it gives the
    same byte), so a compiler's powf differing by an ulp or two cannot change a byte. The other
    GLB merges bytes on each importer."""
    b = np.repeat(np.arange(256, dtype=np.uint8)[:, None], 4, axis=1)
    want = b.astype(np.int64)
    legacy = legacy_importer_colors(b)
    assert legacy.dtype == np.uint16 and np.array_equal(legacy[:, 3], b[:, 3].astype(np.uint16) * 257)
    for importer, version, colors in (
        ("interchange", "5.8", b),
        ("legacy", "4.27", legacy),
        ("legacy", "5.0", legacy),
    ):
        assert np.array_equal(unreal.vertex_color_bytes(colors, importer, version), want), (importer, version)
    linear = unreal.srgb_to_linear_ue(b[1:255, 0] / np.float32(255.0))  # 0 and 255 sit at the ends
    legacy_in = legacy[1:255, 0].astype(np.float32) / np.float32(65535.0)
    for ulps in (-16384, 16384):
        assert np.array_equal(unreal.to_fcolor_srgb_ue5(_nudged(linear, ulps)), want[1:255, 0]), ulps
        assert np.array_equal(unreal.to_fcolor_srgb_ue5(_nudged(legacy_in, ulps)), want[1:255, 0]), ulps
        assert np.array_equal(unreal.to_fcolor_srgb_ue4(_nudged(legacy_in, ulps)), want[1:255, 0]), ulps
    wrong = (("interchange", "5.8", legacy), ("legacy", "5.0", b), ("legacy", "4.27", b))
    for importer, version, colors in wrong:
        got = unreal.vertex_color_bytes(colors, importer, version)
        assert len(np.unique(got[:, 0])) < 256, (importer, version)


def _wide_rig(bones: int = 130) -> bytes:
    """A chain of ``bones`` joints (> 128: the wide11 layout), two vertices per joint, each bound
    to four consecutive joints with weights 0.4, 0.3, 0.2, 0.1, so the third and fourth bones —
    the ones wide11 keeps in TEXCOORD_2 — carry weight. Its clip bends every joint about z."""
    b = GltfBuilder()
    nodes, parent = [], None
    for i in range(bones):
        parent = b.node(f"j{i}", parent, translation=[0, 0 if i == 0 else 0.01, 0])
        nodes.append(parent)
    j = np.repeat(np.arange(bones), 2)
    joints = np.stack([j, j + 1, j + 2, j + 3], 1) % bones
    weights = np.tile([0.4, 0.3, 0.2, 0.1], (len(j), 1))
    pos = np.stack([np.tile([0.05, -0.05], bones), j * 0.01, np.zeros(len(j))], 1)
    mesh = b.mesh("strip", [strip_mesh(b, joints, weights, pos)])
    b.node("strip", mesh=mesh, skin=0)
    bind = np.repeat(np.eye(4)[None], bones, 0)
    bind[:, 1, 3] = np.arange(bones) * 0.01
    b.skin(nodes, np.linalg.inv(bind))
    t = np.array([0.0, 1.0])
    b.animation("bend", [(n, "rotation", "LINEAR", t, axis_angle([0, 0, 1], [0.0, 0.05])) for n in nodes])
    return b.glb()


def test_unreal_holds_a_wide_skeleton_where_interchange_reads_texcoord_2(tmp_path, capsys):
    """A 130-bone bake (wide11: the third and fourth bones in TEXCOORD_2) gets the Unreal profile by
    default, its Custom node wired to UV channel 2, and no legacy copy (that importer reads
    TEXCOORD_0 and TEXCOORD_1 only), with a note. Through Interchange 5.8 it matches the decoder
    within the shaders' 1e-5 of the diagonal; through 5.5, which drops TEXCOORD_2, the same node
    is far off — which is why ``--engine unreal:5.5`` refuses it in one line, before anything is
    written."""
    _gpu()
    src = tmp_path / "wide.glb"
    src.write_bytes(_wide_rig())
    out = tmp_path / "wide"
    assert main(["bake", str(src), "-o", str(out), "--mode", "lbs"]) == 0
    assert "no Unreal Engine copy of the GLB for its legacy importer" in capsys.readouterr().err
    files = read_bake(out)
    assert files.meta["meshes"]["influences"]["layout"] == "wide11"
    entry = {e["name"]: e for e in files.meta["engines"]}["unreal"]
    assert entry["importer"] == "interchange" and not any(LEGACY_SUFFIX in f for f in entry["files"])
    body = (out / "shaders" / "unreal" / "BonevatSkin.custom.hlsl").read_text()
    assert "UV2       Texture Coordinate, Coordinate Index 2" in body
    code = _compile("unreal", out)
    pos, _ = _worst(files, code, unreal.import_bake(files, "interchange", "5.8"), outputs=2, normals=False)
    assert pos <= POSITION_REL, pos
    five_five = unreal.import_bake(files, "interchange", "5.5")
    dropped, _ = _worst(files, code, five_five, outputs=2, normals=False)
    assert dropped > 100 * POSITION_REL, dropped
    refused = tmp_path / "refused"
    for spec in ("unreal:5.5", "unreal:legacy"):
        assert main(["bake", str(src), "-o", str(refused), "--engine", spec]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "TEXCOORD_2" in err[0] and "unreal:5.6" in err[0], err
        assert not refused.exists()
    assert main(["bake", str(src), "-o", str(refused), "--engine", "unreal:5.6"]) == 0
    assert {e["name"]: e for e in read_bake(refused).meta["engines"]}["unreal"]["version"] == "5.6"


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
    import: what each engine's vertex shader reads (Unreal: Interchange on the bake's own GLB, the
    legacy importer on its pre-linearised copy with Unreal 4's and Unreal 5's colour builds, A as
    floor(A · 255.999) or (int)(A · 255 + 0.5), half-float UVs; Unity: b / 255, float UVs with v
    flipped, which its shader undoes; Godot: RGBA8 truncation, and UV2 compressed to 16 bits within 0.0625)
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
        **{f"unreal {which}": (_unreal_import(cesium["lbs"], which), False) for which in UNREAL_IMPORTS},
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
    assert by_name["unreal"]["files"][-1] == f"shaders/unreal/CesiumMan{LEGACY_SUFFIX}.glb"
    assert by_name["unreal"]["importer"] == "interchange+legacy" and "version" not in by_name["unreal"]
    assert by_name["three"]["files"] == [
        "shaders/bonevat.glsl",
        "shaders/bonevat_three.js",
        "shaders/bonevat-sockets.js",
        "shaders/bonevat-lod.js",
    ]


def test_bake_refuses_in_one_line_what_a_named_engine_cannot_hold(tmp_path, capsys):
    out = tmp_path / "u16"
    args = ["bake", str(asset("CesiumMan")), "-o", str(out), "--weight-bits", "16"]
    assert main([*args, "--engine", "unreal"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "8-bit vertex colours" in err[0] and "CesiumMan.glb" in err[0], err
    assert not out.exists()
    assert main([*args, "--engine", "nosuch"]) == 2
    assert "unknown engine 'nosuch'" in capsys.readouterr().err
    for spec, says in (
        ("unreal:9.9", "Unreal version '9.9' is not one bonevat knows"),
        ("unity:2022", "Unity takes no version"),
        ("unreal,unreal:5.4", "engine 'unreal' named twice"),
    ):
        assert main(["bake", str(asset("CesiumMan")), "-o", str(out), "--engine", spec]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0] and "CesiumMan.glb" in err[0], (spec, err)
        assert not out.exists()
    assert main([*args, "--engine", "unity,three"]) == 0  # these keep 16-bit colours
    notes = capsys.readouterr().err
    assert "Unity import:" in notes and "Unreal" not in notes
    meta = json.loads((out / "bonevat.json").read_text())
    assert [e["name"] for e in meta["engines"]] == ["unity", "three"]
    assert not (out / "shaders" / "unreal").exists()


def test_a_named_unreal_version_writes_what_its_importer_needs(tmp_path, capsys):
    """``--engine unreal:4.27`` (the legacy importer) writes the legacy copy and says to import it;
    ``unreal:5.4`` (Interchange) writes no copy and says to import the bake's own GLB; each records
    its importer and version in engines[]."""
    for spec, importer, copy, says in (
        ("unreal:4.27", "legacy", True, "legacy-importer.glb through the legacy glTF Importer"),
        ("unreal:5.4", "interchange", False, "the bake's own <name>.glb through Interchange"),
    ):
        out = tmp_path / spec.replace(":", "-")
        assert main(["bake", str(asset("CesiumMan")), "-o", str(out), "--engine", spec]) == 0
        notes = capsys.readouterr().err
        assert says in notes and ("Interchange (Unreal 5" in notes) == (not copy), (spec, notes)
        (entry,) = json.loads((out / "bonevat.json").read_text())["engines"]
        assert (entry["name"], entry["importer"], entry["version"]) == ("unreal", importer, spec[7:])
        assert any(LEGACY_SUFFIX in f for f in entry["files"]) == copy, entry["files"]
        assert (out / "shaders" / "unreal" / f"CesiumMan{LEGACY_SUFFIX}.glb").exists() == copy


def test_a_default_bake_leaves_out_the_engines_that_cannot_hold_it(tmp_path, capsys):
    from bonevat.engines import check_engines
    from bonevat.errors import InputError

    assert main(["bake", str(asset("CesiumMan")), "-o", str(tmp_path / "b"), "--weight-bits", "16"]) == 0
    err = capsys.readouterr().err
    assert "no Unreal Engine shaders" in err and "no Godot shaders" in err
    meta = json.loads((tmp_path / "b" / "bonevat.json").read_text())
    refused = {e["name"] for e in meta["engines"] if e.get("refused")}
    assert refused == {"unreal", "godot"}
    # a skeleton over 128 bones needs TEXCOORD_2, which Unreal's glTF import reads from 5.6 on
    with pytest.raises(InputError, match="TEXCOORD_2"):
        check_engines(("unreal:5.5",), "wide11", 8, "lbs", "big.glb")
    codes = [n.code for n in check_engines(("unreal",), "wide11", 8, "lbs", "big.glb")]
    assert "engine-copy-skipped" in codes  # no legacy copy: that importer drops TEXCOORD_2
    notes = check_engines(("godot", "unity"), "wide11", 8, "lbs", "big.glb")
    assert notes and all(n.code == "engine-import" and not n.loss for n in notes)
    with pytest.raises(InputError, match="no engine profile"):
        check_engines(("unity",), "compact7", 8, "vertex", "big.glb")
