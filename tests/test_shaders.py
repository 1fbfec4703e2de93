"""Every emitted shader compiles and, run on a real Vulkan driver (lavapipe through wgpu), skins
every vertex of each shared asset as the numpy decoder does."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from conftest import ASSET_NAMES, ROOT, asset, need_tool

from bonevat.bake import BakeOptions, bake
from bonevat.decode import SKINNERS, evaluate, unpack_influences
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake
from bonevat.shaders.compute import WORKGROUP, glsl_kernel, hlsl_kernel, wgsl_kernel

MODES = ("lbs", "matrix", "dqs")
LANGUAGES = ("wgsl", "glsl", "hlsl")
#: The GPU and the decoder do the same float32 arithmetic in a different order (and with fused
#: multiply-adds): positions agree to a few float32 ulps of the largest coordinate, which 1e-5 of
#: the diagonal bounds on every shared asset (as for the decoder against the rig).
POSITION_REL = 1e-5
#: Unit normals: ~30 float32 operations of ≤ ½ ulp each before the normalisation, which may
#: amplify by the inverse of the blend's length (≥ 0.05 wherever skinning is sane): ≤ 4e-5.
NORMAL_ABS = 1e-4


def _gpu():
    from bonevat.gpu.compute import gpu_available
    from bonevat.gpu.spirv import glslang_available

    ok, why = gpu_available()
    need_tool(ok, f"a wgpu adapter (Mesa lavapipe: apt install mesa-vulkan-drivers): {why}")
    ok, why = glslang_available()
    need_tool(ok, f"glslangValidator (apt install glslang-tools): {why}")


@pytest.fixture(scope="module")
def bakes(tmp_path_factory):
    root = tmp_path_factory.mktemp("shader-bakes")
    out = {}
    # parity is checked at chosen times, so the frame grid does not matter: 30 fps keeps the
    # textures small (the chosen rates give RobotExpressive 4.5 times the frames)
    for name in ASSET_NAMES:
        for mode in MODES:
            options = BakeOptions(mode=mode, fps=30.0)
            out[name, mode] = write_bake(bake(asset(name), options), root / f"{name}-{mode}")
    return out


def _inputs(files):
    """Every encoded vertex as the GPU reads it: vec4 arrays (UVs through float16, colours unorm8)."""
    cols = {k: [] for k in ("pos", "nrm", "tan", "col", "uv")}
    for _, prims in files.meshes:
        for p in prims:
            v = len(p.positions)
            one = np.ones((v, 1), np.float32)
            zero = np.zeros((v, 1), np.float32)
            nrm = p.normals if p.normals is not None else np.zeros((v, 3), np.float32)
            tan = p.tangents if p.tangents is not None else np.zeros((v, 4), np.float32)
            uv2 = p.uv2 if p.uv2 is not None else np.zeros((v, 2), np.float32)
            cols["pos"].append(np.hstack([p.positions, one]))
            cols["nrm"].append(np.hstack([nrm, zero]))
            cols["tan"].append(tan)
            cols["col"].append(p.color.astype(np.float32) / np.float32(np.iinfo(p.color.dtype).max))
            cols["uv"].append(np.hstack([p.uv1, uv2]).astype(np.float16).astype(np.float32))
    return [np.ascontiguousarray(np.concatenate(cols[k]), dtype=np.float32) for k in cols]


def _expected_tangents(files, clip, t, loop, interpolate):
    tex = files.texture
    texels = tex.pose(clip, t, loop=loop, interpolate=interpolate)
    layout = files.meta["meshes"]["influences"]["layout"]
    out = []
    for _, prims in files.meshes:
        for p in prims:
            tan = p.tangents if p.tangents is not None else np.zeros((len(p.positions), 4), np.float32)
            bones, w = unpack_influences(p.color, p.uv1, p.uv2, layout)
            _, t_out = SKINNERS[tex.layout.mode](p.positions, tan[:, :3], bones, w, texels, tex.pivots)
            out.append(t_out)
    return np.concatenate(out)


def _max_abs(a: np.ndarray) -> float:
    return float(np.abs(a).max()) if a.size else 0.0


def _compile(language, meta, interpolate):
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    if language == "wgsl":
        return wgsl_kernel(meta, interpolate)
    if language == "glsl":
        return compile_glsl(glsl_kernel(meta, interpolate))
    return compile_hlsl(hlsl_kernel(meta, interpolate), "main")


def _check_on_gpu(files, interpolate: bool, times=(0.0, 0.37, 1.3)) -> None:
    """Every language's kernel on lavapipe against the decoder, for every clip at fractions
    ``times`` of its duration (1.3: past the end, where looping wraps and clamping holds)."""
    from bonevat.gpu.compute import run_compute

    meta = files.meta
    inputs = _inputs(files)
    count = len(inputs[0])
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    diag = np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])
    has_tangent = np.linalg.norm(inputs[2][:, :3], axis=1) > 0.5
    has_normal = np.linalg.norm(inputs[1][:, :3], axis=1) > 0.5
    for language in LANGUAGES:
        code = _compile(language, meta, interpolate)
        for ci, clip in enumerate(meta["clips"]):
            cases = [(f * clip["duration"] + (0.01 if f > 1 else 0.0), True) for f in times]
            cases += [(t, False) for t, _ in cases if t > clip["duration"]]
            for t, loop in cases:
                uniform = np.array([t, ci, float(loop), count], np.float32).tobytes()
                pos, nrm, tan = run_compute(
                    code,
                    "main",
                    storage_in=inputs,
                    storage_out=[((count, 4), np.float32)] * 3,
                    uniform=uniform,
                    texture=image,
                    workgroups=-(-count // WORKGROUP),
                )
                want_p, want_n = evaluate(files, ci, t, loop=loop, interpolate=interpolate, normals=True)
                where = f"{language} {clip['name']} t={t:.3f} loop={loop}"
                rel = np.linalg.norm(pos[:, :3] - want_p, axis=1) / diag
                assert rel.max() <= POSITION_REL, (where, rel.max())
                assert _max_abs(nrm[has_normal, :3] - want_n[has_normal]) <= NORMAL_ABS, where
                if has_tangent.any():
                    want_t = _expected_tangents(files, ci, t, loop, interpolate)
                    assert _max_abs(tan[has_tangent, :3] - want_t[has_tangent]) <= NORMAL_ABS, where


@pytest.mark.parametrize("interpolate", [True, False], ids=["interp", "nointerp"])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", ASSET_NAMES)
def test_shaders_match_the_decoder_on_lavapipe(bakes, name, mode, interpolate):
    _gpu()
    _check_on_gpu(read_bake(bakes[name, mode]), interpolate)


#: Soldier's Walk (31 frames at --fps 30) at --max-size 76: a frame of 98 (lbs, dqs) or 147 (matrix) texels
#: spans 7 texture rows of 7 bones, and its 224 rows wrap into 3 column blocks, some frames
#: straddling two blocks (76 is not a multiple of 7).
SPLIT_OPTIONS = {"clips": ("Walk",), "max_size": 76, "fps": 30.0}


@pytest.mark.parametrize("mode", MODES)
def test_shaders_address_frames_that_span_several_texture_rows(tmp_path, mode):
    """The split addressing (texture.layout.address) in every language, on lavapipe, against the
    decoder; and the emitted files still compile as engines use them."""
    _gpu()
    out = write_bake(bake(asset("Soldier"), BakeOptions(mode=mode, **SPLIT_OPTIONS)), tmp_path / mode)
    files = read_bake(out)
    lay = files.texture.layout
    assert lay.rows_per_frame > 1 and lay.blocks > 1 and lay.height % lay.rows_per_frame
    assert max(files.meta["texture"]["width"], files.meta["texture"]["height"]) <= 76
    _check_on_gpu(files, interpolate=True, times=(0.37, 1.3))
    _compile_emitted(out, tmp_path)


def _glsl_vertex(es: bool) -> str:
    """A vertex stage calling bv_skin, with (GLSL 4.50) or without (ES 3.00) explicit locations."""
    names = ["vec3 position", "vec3 normal", "vec4 tangent", "vec4 color", "vec2 uv1", "vec2 uv2"]
    ins = "\n".join(f"{'' if es else f'layout(location = {i}) '}in {n};" for i, n in enumerate(names))
    out = "out vec3 v_normal;" if es else "layout(location = 0) out vec3 v_normal;"
    return f"""
{ins}
{out}
void main() {{
    vec3 p, n, t;
    bv_skin(position, normal, tangent.xyz, color, uv1, uv2, 1, 0.25, true, p, n, t);
    v_normal = n;
    gl_Position = vec4(p, 1.0);
}}
"""


HLSL_VERTEX = """
float4 main(float3 position : POSITION, float3 normal : NORMAL, float4 tangent : TANGENT,
            float4 color : COLOR0, float2 uv1 : TEXCOORD1, float2 uv2 : TEXCOORD2) : SV_Position
{
    float3 p, n, t;
    bv_skin(position, normal, tangent.xyz, color, uv1, uv2, 1, 0.25, true, p, n, t);
    return float4(p + 0.0 * n, 1.0);
}
"""

WGSL_VERTEX = """
@vertex
fn vs(@location(0) position: vec3<f32>, @location(1) normal: vec3<f32>, @location(2) tangent: vec4<f32>,
      @location(3) color: vec4<f32>, @location(4) uv1: vec2<f32>, @location(5) uv2: vec2<f32>)
      -> @builtin(position) vec4<f32> {
    let s = bv_skin(position, normal, tangent.xyz, color, uv1, uv2, 1, 0.25, true);
    return vec4<f32>(s.position, 1.0);
}
"""


@pytest.mark.parametrize("mode", MODES)
def test_emitted_shaders_compile_as_engines_use_them(bakes, tmp_path, mode):
    """The files in shaders/ as shipped: GLSL 4.50 and GLSL ES 3.00 vertex stages, an HLSL vertex
    stage, and WGSL through wgpu's own compiler."""
    _gpu()
    _compile_emitted(bakes["Soldier", mode], tmp_path)


def _compile_emitted(out, tmp_path) -> None:
    from bonevat.gpu.compute import compile_wgsl
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    meta = json.loads((out / "bonevat.json").read_text())
    folder = out / meta["shaders"]["folder"]
    glsl = (folder / meta["shaders"]["glsl"]).read_text()
    vulkan = "#version 450\n#extension GL_EXT_samplerless_texture_functions : require\n"
    vulkan += "layout(set = 0, binding = 1) uniform texture2D bv_bones;\n"
    compile_glsl(vulkan + glsl + _glsl_vertex(es=False), stage="vert")
    es = "#version 300 es\nprecision highp float;\nprecision highp int;\nuniform highp sampler2D bv_bones;\n"
    es_file = tmp_path / "bonevat_es300.vert"
    es_file.write_text(es + glsl + _glsl_vertex(es=True))
    proc = subprocess.run([shutil.which("glslangValidator"), str(es_file)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    hlsl = (folder / meta["shaders"]["hlsl"]).read_text()
    compile_hlsl("Texture2D<float4> bv_bones : register(t1);\n" + hlsl + HLSL_VERTEX, "main", stage="vert")
    wgsl = (folder / meta["shaders"]["wgsl"]).read_text()
    compile_wgsl("@group(0) @binding(1) var bv_bones: texture_2d<f32>;\n" + wgsl + WGSL_VERTEX)
    # three.js: the bake carries bonevat-three as shipped, which splices this GLSL into three.js's
    # materials with the row origin of EXRLoader's texture (bottom-up); it runs in Chromium in
    # tests/test_browser.py. Here: the same ES 3.00 source with that define compiles.
    from bonevat.web import three_module_text

    assert (folder / meta["shaders"]["threejs"]).read_text() == three_module_text()
    es_file.write_text(es + "#define BV_ROW_ORIGIN_TOP 0\n" + glsl + _glsl_vertex(es=True))
    proc = subprocess.run([shutil.which("glslangValidator"), str(es_file)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_shader_stats_fetch_counts_follow_the_texel_layouts(bakes):
    """Fetches per vertex, from compiled SPIR-V, are what each layout implies: per influence, its
    texels once per blended frame (the pivots are constants of the shader, not fetched)."""
    _gpu()
    from bonevat.encode.layout import TEXEL_LAYOUTS
    from bonevat.shaders.stats import shader_stats

    metas = {m: json.loads((bakes["CesiumMan", m] / "bonevat.json").read_text()) for m in MODES}
    rows = shader_stats(metas)
    # a mode's row is named exactly "bonevat MODE"; rows of other tables ("bonevat MODE cross-fade",
    # "bonevat MODE root motion") or any new row must not be parsed as one
    by_name = {f"bonevat {m}": m for m in MODES}
    modes = [r for r in rows if r["shader"] in by_name]
    assert len(modes) == len(MODES) * 2 * 2, rows  # interpolation on and off, GLSL and HLSL
    for r in modes:
        spec = TEXEL_LAYOUTS[by_name[r["shader"]]]
        frames = 2 if r["interpolation"] else 1
        assert r["fetches"] == 4 * spec.texels_per_bone * frames, r
        assert r["instructions"] > 0
    baselines = {r["shader"]: r["fetches"] for r in rows if not r["shader"].startswith("bonevat ")}
    assert list(baselines.values()) == [16, 4]
    committed = (ROOT / "docs" / "shader-stats.md").read_text()
    for r in rows:
        assert (
            f"| {r['shader']} | {r['language']} | {'yes' if r['interpolation'] else 'no'} | {r['fetches']} |"
            in committed
        )


def test_shaders_read_sixteen_bit_weights_with_the_same_code(tmp_path):
    """UNORM16 COLOR_0: the same shader decodes it (i0 stored as i0 · 257); WGSL and HLSL on lavapipe."""
    _gpu()
    from bonevat.gpu.compute import run_compute

    files = read_bake(write_bake(bake(asset("CesiumMan"), BakeOptions(weight_bits=16)), tmp_path / "c16"))
    meta = files.meta
    inputs = _inputs(files)
    count = len(inputs[0])
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    diag = meta["meshes"]["items"][0]["diagonal"]
    want, _ = evaluate(files, 0, 0.61, loop=True, normals=True)
    for language in ("wgsl", "hlsl"):
        pos, _, _ = run_compute(
            _compile(language, meta, True),
            "main",
            storage_in=inputs,
            storage_out=[((count, 4), np.float32)] * 3,
            uniform=np.array([0.61, 0, 1, count], np.float32).tobytes(),
            texture=image,
            workgroups=-(-count // WORKGROUP),
        )
        assert np.linalg.norm(pos[:, :3] - want, axis=1).max() / diag <= POSITION_REL, language


def test_shader_pivots_are_the_texture_pivot_row(bakes, tmp_path):
    """The pivot table each shader carries holds exactly the pivot row's texels (float32 text
    round-trips), and the shader that reads the row instead (BV_PIVOT_FETCH 1) skins the same on
    lavapipe."""
    _gpu()
    import re

    from bonevat.gpu.compute import run_compute
    from bonevat.gpu.spirv import compile_glsl

    files = read_bake(bakes["RiggedSimple", "lbs"])
    folder = bakes["RiggedSimple", "lbs"] / files.meta["shaders"]["folder"]
    want = files.texture.pivots.astype(np.float32)
    for name, pattern in (
        ("glsl", r"vec4\(([^()]*)\)"),
        ("hlsl", r"float4\(([^()]*)\)"),
        ("wgsl", r"vec4<f32>\(([^()]*)\)"),
    ):
        text = (folder / files.meta["shaders"][name]).read_text()
        table = re.search(r"BV_PIVOT\b[^=]*=([^;]*);", text).group(1)
        got = np.array([[float(v) for v in m.split(",")] for m in re.findall(pattern, table)], np.float32)
        assert got.shape == (len(want), 4) and np.array_equal(got[:, :3], want) and not got[:, 3].any(), name
    inputs = _inputs(files)
    count = len(inputs[0])
    image = files.texture.image.astype(np.float16 if files.meta["precision"] == "half" else np.float32)
    uniform = np.array([0.37, 0, 1, count], np.float32).tobytes()
    out = []
    for fetch in (0, 1):
        code = compile_glsl(
            glsl_kernel(files.meta, True).replace(
                "#define BV_INTERPOLATE", f"#define BV_PIVOT_FETCH {fetch}\n#define BV_INTERPOLATE", 1
            )
        )
        pos, _, _ = run_compute(
            code,
            "main",
            storage_in=inputs,
            storage_out=[((count, 4), np.float32)] * 3,
            uniform=uniform,
            texture=image,
            workgroups=-(-count // WORKGROUP),
        )
        out.append(pos)
    want_p, _ = evaluate(files, 0, 0.37, loop=True, normals=True)
    diag = files.meta["meshes"]["items"][0]["diagonal"]
    for pos in out:
        assert np.linalg.norm(pos[:, :3] - want_p, axis=1).max() / diag <= POSITION_REL


@pytest.mark.parametrize("mode", ["lbs", "matrix"])
def test_shaders_find_frames_in_sections(tmp_path, mode):
    """A clip whose frames are in sections (a burst of fast turning, bonevat.stages.sections): every
    language on lavapipe against the decoder's ClipRows.sections at times in each section, past the
    end (looping wraps, clamping holds) and in the wrap interval."""
    _gpu()
    from rigs import turning_rig_glb

    t = np.arange(49) / 24
    speed = np.where((np.arange(48) >= 20) & (np.arange(48) < 24), 8.0, 0.3)
    angle = np.concatenate([[0.0], np.cumsum(speed / 24)])
    (tmp_path / "burst.glb").write_bytes(turning_rig_glb({"burst": (t, angle)}))
    files = read_bake(write_bake(bake(tmp_path / "burst.glb", BakeOptions(mode=mode)), tmp_path / "b"))
    assert len(files.meta["clips"][0]["sections"]["runs"]) > 1
    _check_on_gpu(files, True, times=(0.0, 0.3, 0.43, 0.45, 0.47, 0.52, 0.8, 0.999, 1.3))


def test_shaders_hold_the_demo_creature_s_step_jumps(tmp_path):
    """The demo creature's STEP jumps held by frame pairs (sway's blinks at 0.9 and 1.05 s, nod's
    snaps at 0.5, 1.0 and 1.5 s; bonevat.sample.sectioned_grid): every language on lavapipe against
    the decoder just before, at and just after each jump (fractions of each clip's duration), and
    past the end. A shader blending across a pair would show half the jump there."""
    _gpu()
    from bonevat.demo import creature_glb

    (tmp_path / "c.glb").write_bytes(creature_glb())
    files = read_bake(write_bake(bake(tmp_path / "c.glb"), tmp_path / "b"))
    assert "sections" in files.meta["clips"][0] and "sections" in files.meta["clips"][2]
    sway = (0.9 / 2.0, 1.05 / 2.0)
    nod = (1 / 3, 2 / 3, 1.0)
    times = sorted({f + d for f in (*sway, *nod) for d in (-1e-4, 0.0, 1e-4)} | {0.2, 1.3})
    _check_on_gpu(files, True, times=tuple(times))
