"""Motion vectors: bv_skin_motion returns the vertex at t and at the previous frame's time t − dt.

The decoder's evaluate_motion is the decoder at both times; every language's bv_skin_motion runs on
lavapipe against it, on both paths of the shared fetches (both times in one frame interval: one pair
of fetches; in two intervals: two pairs), across loop wraps and clip ends, interpolation on and off.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import asset
from test_shaders import LANGUAGES, MODES, NORMAL_ABS, POSITION_REL, _expected_tangents, _gpu, _inputs

from bonevat.bake import BakeOptions, bake
from bonevat.decode import evaluate, evaluate_motion, frame_position, frame_times
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake
from bonevat.shaders.compute import WORKGROUP, glsl_motion_kernel, hlsl_motion_kernel, wgsl_motion_kernel

ASSETS = ("CesiumMan", "Soldier")


@pytest.fixture(scope="module")
def motion_bakes(tmp_path_factory):
    root = tmp_path_factory.mktemp("motion-bakes")
    return {
        (name, mode): write_bake(bake(asset(name), BakeOptions(mode=mode)), root / f"{name}-{mode}")
        for name in ASSETS
        for mode in MODES
    }


def motion_cases(rows) -> list[tuple[str, float, float, bool]]:
    """(label, t, dt, loop) placed at fractions of the clip's frame intervals (each its own length
    where frames are in sections; a STEP jump's held pair, two frames at one time, is no interval),
    every fraction ≥ 0.1 interval away from a frame so that float32 time arithmetic cannot move a
    sample to the neighbouring frame."""
    if rows.frames < 2:  # a one-frame clip (Soldier's TPose) shows its pose at any time
        ft, wrap = np.arange(2) / 30.0, 1 / 30.0
    else:  # frame times: even, or in sections (each interval's own length)
        ft, wrap = frame_times(rows), 1.0 / rows.rate  # the loop's wrap interval: one last-rate frame

    def at(k, f):  # f of the way from frame k to k + 1
        return ft[k] + f * (ft[k + 1] - ft[k])

    h = np.diff(ft)
    k = min(max(int(0.37 * (len(ft) - 1)), 2), len(ft) - 2) if len(ft) > 3 else len(ft) - 2
    played = np.flatnonzero(h > 0)  # a STEP jump's held pair of frames shares one time: no interval
    k = int(played[np.argmin(np.abs(played - k))])
    last = h[played[-1]]
    return [
        ("same interval", at(k, 0.7), 0.4 * h[k], True),
        ("two intervals", at(k, 0.2), 0.2 * h[k] + 0.5 * h[max(k - 1, 0)], True),
        ("several frames back", at(k, 0.6), at(k, 0.6) - at(max(k - 2, 0), 0.3) + 2.0 * h[0] * (k < 2), True),
        ("loop wrap below 0", at(0, 0.2), 0.2 * h[0] + 0.5 * wrap, True),
        ("clamped below 0", at(0, 0.2), 0.2 * h[0] + 0.5 * wrap, False),
        ("loop wrap past the period", rows.period + 0.1 * h[0], 0.1 * h[0] + 0.2 * wrap, True),
        ("clamped past the end", rows.duration + 0.3 * last, 0.8 * last, False),
        ("clamped past the end, same frame", rows.duration + 0.6 * last, 0.2 * last, False),
    ]


def _shared_rows(rows, t, dt, loop) -> bool:
    """Whether both times fall in the same frame interval (the shaders' one-pair path)."""
    a, _, _ = frame_position(rows, t, loop)
    pa, _, _ = frame_position(rows, t - dt, loop)
    return int(a) == int(pa)


def test_motion_cases_reach_both_paths_and_both_wraps(motion_bakes):
    """The cases are what their labels say, on every clip with frames to move between."""
    for name in ASSETS:
        files = read_bake(motion_bakes[name, "lbs"])
        for rows in files.texture.clips:
            if rows.frames < 4:
                continue
            cases = {label: (t, dt, loop) for label, t, dt, loop in motion_cases(rows)}
            shared = {label: _shared_rows(rows, *c) for label, c in cases.items()}
            assert shared["same interval"] and shared["clamped below 0"], shared
            assert shared["clamped past the end, same frame"], shared
            assert not shared["two intervals"] and not shared["several frames back"], shared
            assert not shared["loop wrap below 0"] and not shared["loop wrap past the period"], shared
            assert not shared["clamped past the end"], shared
            t, dt, _ = cases["loop wrap below 0"]
            assert t - dt < 0 < t
            a, _, _ = frame_position(rows, t - dt, True)
            assert int(a) >= rows.frames - 2  # wrapped to the end of the loop


def test_evaluate_motion_is_the_decoder_at_the_previous_time(motion_bakes):
    files = read_bake(motion_bakes["CesiumMan", "lbs"])
    rows = files.texture.clips[0]
    r = rows.rate
    for loop in (True, False):
        for interpolate in (True, False):
            now, prev = evaluate_motion(files, 0, 0.2 / r, 0.5 / r, loop=loop, interpolate=interpolate)
            assert np.array_equal(now, evaluate(files, 0, 0.2 / r, loop=loop, interpolate=interpolate)[0])
            at = rows.period - 0.3 / r if loop else 0.0
            want, _ = evaluate(files, 0, at, loop=loop, interpolate=interpolate)
            diag = files.meta["meshes"]["items"][0]["diagonal"]
            # the wrapped time differs from t − dt mod period by float64 rounding only
            assert np.abs(prev - want).max() <= 1e-6 * diag
            if loop:  # (clamped: CesiumMan holds its first pose over frames 0 and 1)
                assert np.abs(prev - now).max() > 1e-3 * diag  # the figure is a real motion


def _compile(language, meta, interpolate, influences=4):
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    if language == "wgsl":
        return wgsl_motion_kernel(meta, interpolate, influences)
    if language == "glsl":
        return compile_glsl(glsl_motion_kernel(meta, interpolate, influences))
    return compile_hlsl(hlsl_motion_kernel(meta, interpolate, influences), "main")


@pytest.mark.parametrize("interpolate", [True, False], ids=["interp", "nointerp"])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", ASSETS)
def test_motion_shaders_match_the_decoder_on_lavapipe(motion_bakes, name, mode, interpolate):
    """Position, previous position, normal and tangent of bv_skin_motion, every language, against
    the decoder at t and t − dt, within the tolerances of bv_skin's own parity test."""
    _gpu()
    from bonevat.gpu.compute import run_compute

    files = read_bake(motion_bakes[name, mode])
    meta = files.meta
    inputs = _inputs(files)
    count = len(inputs[0])
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    diag = np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])
    has_normal = np.linalg.norm(inputs[1][:, :3], axis=1) > 0.5
    has_tangent = np.linalg.norm(inputs[2][:, :3], axis=1) > 0.5
    moved = 0.0
    for language in LANGUAGES:
        code = _compile(language, meta, interpolate)
        for ci, rows in enumerate(files.texture.clips):
            for label, t, dt, loop in motion_cases(rows):
                uniform = np.array([t, ci, float(loop), count, dt, 0, 0, 0], np.float32).tobytes()
                pos, prev, nrm, tan = run_compute(
                    code,
                    "main",
                    storage_in=inputs,
                    storage_out=[((count, 4), np.float32)] * 4,
                    uniform=uniform,
                    texture=image,
                    workgroups=-(-count // WORKGROUP),
                )
                want_p, want_prev = evaluate_motion(files, ci, t, dt, loop=loop, interpolate=interpolate)
                _, want_n = evaluate(files, ci, t, loop=loop, interpolate=interpolate, normals=True)
                where = f"{language} {meta['clips'][ci]['name']} {label} t={t:.4f} dt={dt:.4f}"
                rel = np.linalg.norm(pos[:, :3] - want_p, axis=1) / diag
                assert rel.max() <= POSITION_REL, (where, "position", rel.max())
                rel = np.linalg.norm(prev[:, :3] - want_prev, axis=1) / diag
                assert rel.max() <= POSITION_REL, (where, "previous position", rel.max())
                assert np.abs(nrm[has_normal, :3] - want_n[has_normal]).max() <= NORMAL_ABS, where
                if has_tangent.any():
                    want_t = _expected_tangents(files, ci, t, loop, interpolate)
                    assert np.abs(tan[has_tangent, :3] - want_t[has_tangent]).max() <= NORMAL_ABS, where
                moved = max(moved, float((np.linalg.norm(want_prev - want_p, axis=1) / diag).max()))
    # the previous positions are not the current ones: a kernel returning p(t) twice fails above
    assert moved > 1000 * POSITION_REL


def test_shader_stats_motion_fetches_share_one_pair_within_an_interval(motion_bakes):
    """From compiled SPIR-V, fetches along the cheapest and the dearest path of bv_skin_motion: in
    one frame interval exactly bv_skin's (one pair of frames serves both times; the pivots are
    shader constants), in two the previous frames' texels on top; and the committed table shows
    them."""
    _gpu()
    import json

    from conftest import ROOT

    from bonevat.encode.layout import TEXEL_LAYOUTS
    from bonevat.shaders.stats import motion_stats, shader_stats

    metas = {m: json.loads((motion_bakes["CesiumMan", m] / "bonevat.json").read_text()) for m in MODES}
    skin = {(r["shader"], r["language"], r["interpolation"]): r["fetches"] for r in shader_stats(metas)}
    committed = (ROOT / "docs" / "shader-stats.md").read_text()
    rows = motion_stats(metas)
    assert len(rows) == 2 * 2 * len(MODES)
    for r in rows:
        mode = r["shader"].split()[1]
        spec = TEXEL_LAYOUTS[mode]
        frames = 2 if r["interpolation"] else 1
        assert r["fetches_shared"] == skin[f"bonevat {mode}", r["language"], r["interpolation"]], r
        assert r["fetches_shared"] == 4 * spec.texels_per_bone * frames, r
        assert r["fetches_two"] == 4 * 2 * spec.texels_per_bone * frames, r
        line = f"| {r['shader']} | {r['language']} | {'yes' if r['interpolation'] else 'no'} | "
        assert line + f"{r['fetches_shared']} | {r['fetches_two']} |" in committed, r


def test_path_fetches_sees_a_branch(tmp_path):
    """path_fetches counts per path, not per module: a fetch behind a branch is on one path only."""
    _gpu()
    from bonevat.gpu.spirv import compile_glsl
    from bonevat.shaders.stats import path_fetches

    src = """#version 450
#extension GL_EXT_samplerless_texture_functions : require
layout(set = 0, binding = 1) uniform texture2D tex;
layout(set = 0, binding = 0) uniform U { vec4 u; };
layout(location = 0) out vec4 o;
void main() {
    vec4 a = texelFetch(tex, ivec2(0, 0), 0);
    if (u.x > 0.5) a += texelFetch(tex, ivec2(int(u.y), 1), 0) * texelFetch(tex, ivec2(int(u.z), 2), 0);
    o = a;
}
"""
    assert path_fetches(compile_glsl(src, stage="frag")) == (1, 3)


def test_eval_cli_writes_the_previous_positions(motion_bakes, tmp_path):
    """``bonevat eval --previous DT``: the last three columns are the decoder at t − dt."""
    from click.testing import CliRunner

    from bonevat.cli import cli

    folder = motion_bakes["CesiumMan", "lbs"]
    files = read_bake(folder)
    name = files.meta["clips"][0]["name"]
    for extra, loop in (([], True), (["--clamp"], False)):
        out = tmp_path / f"e{len(extra)}.npy"
        args = ["eval", str(folder), "--clip", name, "--time", "0.01", "--previous", "0.02", "--normals"]
        res = CliRunner().invoke(cli, args + extra + ["-o", str(out)])
        assert res.exit_code == 0, res.output
        got = np.load(out)
        now, prev = evaluate_motion(files, 0, 0.01, 0.02, loop=loop)
        assert got.shape == (len(now), 9)
        assert np.array_equal(got[:, :3], now) and np.array_equal(got[:, 6:], prev)
        _, nrm = evaluate(files, 0, 0.01, loop=loop, normals=True)
        assert np.array_equal(got[:, 3:6], nrm)


def test_verify_reports_the_velocity_error_against_the_rig(motion_bakes):
    """verify's velocity figure, recomputed from the public pieces: the decoder's evaluate_motion
    (clamped, as verify plays) against the rig skinned per the glTF spec at t and t − dt."""
    from bonevat.combine import combine
    from bonevat.decode import skin_matrices
    from bonevat.sample import sample_deltas
    from bonevat.verify import VELOCITY_DT, _mesh_vertices, report_text, verify

    folder = motion_bakes["CesiumMan", "lbs"]
    report = verify(folder, midpoints=False)
    d = report.to_dict()
    assert d["velocity"]["dt"] == VELOCITY_DT and d["velocity"]["unit"] == "mesh diagonals per second"
    assert "velocity (motion vectors, dt = 1/60 s)" in report_text(report)
    files = read_bake(folder)
    character = combine([asset("CesiumMan")])
    (mv,) = _mesh_vertices(files, character)
    clip = character.scene.clips[0]
    rows = files.texture.clips[0]
    times = frame_times(rows)  # even, or in sections
    prev_times = np.clip(times - VELOCITY_DT, 0.0, clip.duration)
    rig = skin_matrices(mv.positions64, mv.src_bones, mv.src_weights, sample_deltas(character, clip, times))
    rig_prev = skin_matrices(
        mv.positions64, mv.src_bones, mv.src_weights, sample_deltas(character, clip, prev_times)
    )
    err = []
    for k, t in enumerate(times):
        now, prev = evaluate_motion(files, 0, t, VELOCITY_DT, loop=False)
        err.append(np.linalg.norm((now - prev) - (rig[k] - rig_prev[k]), axis=-1) / VELOCITY_DT)
    rel = np.concatenate(err) / mv.diagonal
    # both sides are float32 decodes of the same texels (≤ a few ulps, 1e-6 of the diagonal), the
    # difference of two of them divided by dt
    slack = 2 * 1e-6 / VELOCITY_DT
    assert abs(d["velocity"]["velocity_max_rel"] - rel.max()) <= slack
    assert abs(d["velocity"]["velocity_p99_rel"] - np.percentile(rel, 99)) <= slack
    # the figure measures something: the bake's interpolation at t − dt, an order of magnitude above
    # the decodes' rounding (CesiumMan's 72 fps default grid leaves about 50× it)
    assert rel.max() > 10 * slack


GLSL_MOTION_VERTEX = """
{ins}
{out}
void main() {{
    vec3 p, pp, n, t;
    bv_skin_motion(position, normal, tangent.xyz, color, uv1, uv2, 0, 0.25, 1.0 / 60.0, true, p, pp, n, t);
    v_previous = pp + 0.0 * (n + t);
    gl_Position = vec4(p, 1.0);
}}
"""

HLSL_MOTION_VERTEX = """
float4 main(float3 position : POSITION, float3 normal : NORMAL, float4 tangent : TANGENT,
            float4 color : COLOR0, float2 uv1 : TEXCOORD1, float2 uv2 : TEXCOORD2,
            out float3 previous : TEXCOORD0) : SV_Position
{
    float3 p, n, t;
    bv_skin_motion(BV_TEXTURE position, normal, tangent.xyz, color, uv1, uv2, 0, 0.25, 1.0 / 60.0, true,
                   p, previous, n, t);
    return float4(p + 0.0 * (n + t), 1.0);
}
"""

WGSL_MOTION_VERTEX = """
struct VsOut { @builtin(position) position: vec4<f32>, @location(0) previous: vec3<f32> }
@vertex
fn vs(@location(0) position: vec3<f32>, @location(1) normal: vec3<f32>, @location(2) tangent: vec4<f32>,
      @location(3) color: vec4<f32>, @location(4) uv1: vec2<f32>, @location(5) uv2: vec2<f32>) -> VsOut {
    let s = bv_skin_motion(position, normal, tangent.xyz, color, uv1, uv2, 0, 0.25, 1.0 / 60.0, true);
    return VsOut(vec4<f32>(s.position, 1.0), s.previous_position);
}
"""


@pytest.mark.parametrize("mode", MODES)
def test_emitted_motion_shaders_compile_as_engines_use_them(motion_bakes, tmp_path, mode):
    """bv_skin_motion in the shipped files: GLSL 4.50 and GLSL ES 3.00 vertex stages, HLSL with the
    texture global and as a parameter (BV_TEXTURE_PARAMETER, as the engine profiles include it),
    and WGSL through wgpu's compiler."""
    _gpu()
    import json
    import shutil
    import subprocess

    from bonevat.gpu.compute import compile_wgsl
    from bonevat.gpu.spirv import compile_hlsl

    out = motion_bakes["Soldier", mode]
    meta = json.loads((out / "bonevat.json").read_text())
    folder = out / meta["shaders"]["folder"]
    glsl = (folder / meta["shaders"]["glsl"]).read_text()
    names = ["vec3 position", "vec3 normal", "vec4 tangent", "vec4 color", "vec2 uv1", "vec2 uv2"]
    heads = {
        "450": "#version 450\n#extension GL_EXT_samplerless_texture_functions : require\n"
        "layout(set = 0, binding = 1) uniform texture2D bv_bones;\n",
        "es300": "#version 300 es\nprecision highp float;\nprecision highp int;\n"
        "uniform highp sampler2D bv_bones;\n",
    }
    for version, head in heads.items():
        es = version == "es300"
        ins = "\n".join(f"{'' if es else f'layout(location = {i}) '}in {n};" for i, n in enumerate(names))
        vout = "out vec3 v_previous;" if es else "layout(location = 0) out vec3 v_previous;"
        path = tmp_path / f"motion_{version}.vert"
        path.write_text(head + glsl + GLSL_MOTION_VERTEX.format(ins=ins, out=vout))
        cmd = [
            shutil.which("glslangValidator"),
            *([] if es else ["-V", "-o", str(tmp_path / "m.spv")]),
            str(path),
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, (version, proc.stdout + proc.stderr)
    hlsl = (folder / meta["shaders"]["hlsl"]).read_text()
    compile_hlsl(
        "Texture2D<float4> bv_bones : register(t1);\n" + hlsl + HLSL_MOTION_VERTEX, "main", stage="vert"
    )
    param = "#define BV_TEXTURE_PARAMETER 1\nTexture2D<float4> tex : register(t1);\n" + hlsl
    param += HLSL_MOTION_VERTEX.replace("bv_skin_motion(BV_TEXTURE ", "bv_skin_motion(tex, ")
    compile_hlsl(param, "main", stage="vert")
    wgsl = (folder / meta["shaders"]["wgsl"]).read_text()
    compile_wgsl("@group(0) @binding(1) var bv_bones: texture_2d<f32>;\n" + wgsl + WGSL_MOTION_VERTEX)


@pytest.mark.parametrize("mode", MODES)
def test_motion_position_is_bv_skins_bit_for_bit_on_lavapipe(motion_bakes, mode):
    """bv_skin_motion's current position, normal and tangent are bv_skin's, with every influence
    LOD (BV_INFLUENCES 4, 2, 1): the same expressions in the same order on the same texels (the
    helpers are inlined), so lavapipe's compiler emits the same arithmetic; bv_skin is left as it was."""
    _gpu()
    from bonevat.gpu.compute import run_compute
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl
    from bonevat.shaders.compute import glsl_kernel, hlsl_kernel, wgsl_kernel

    def skin_kernel(language, meta, interpolate, influences):
        if language == "wgsl":
            return wgsl_kernel(meta, interpolate, influences=influences)
        if language == "glsl":
            return compile_glsl(glsl_kernel(meta, interpolate, influences=influences))
        return compile_hlsl(hlsl_kernel(meta, interpolate, influences=influences), "main")

    files = read_bake(motion_bakes["Soldier", mode])
    meta = files.meta
    inputs = _inputs(files)
    n = len(inputs[0])
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    kw = dict(storage_in=inputs, texture=image, workgroups=-(-n // WORKGROUP))
    for language in LANGUAGES:
        for interpolate, influences in ((True, 4), (False, 4), (True, 2), (True, 1)):
            skin = run_compute(
                skin_kernel(language, meta, interpolate, influences),
                "main",
                storage_out=[((n, 4), np.float32)] * 3,
                uniform=np.array([0.41, 1, 1, n], np.float32).tobytes(),
                **kw,
            )
            motion = run_compute(
                _compile(language, meta, interpolate, influences),
                "main",
                storage_out=[((n, 4), np.float32)] * 4,
                uniform=np.array([0.41, 1, 1, n, 1 / 60, 0, 0, 0], np.float32).tobytes(),
                **kw,
            )
            for a, b in zip(skin, (motion[0], motion[2], motion[3]), strict=True):
                # (Soldier has no tangents: both normalise a zero vector to NaN)
                assert np.array_equal(a, b, equal_nan=True), (language, interpolate, influences)
