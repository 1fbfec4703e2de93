"""Cross-fades between two clips (bv_skin_blend): the decoder's pose_blend is the spec; every
language's kernel on lavapipe matches it; the CLI writes it; verify measures it against the rig
blended joint by joint."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from conftest import asset
from preview_probe import bake_texture, probe_inputs, probe_wgsl, run_probe
from test_shaders import NORMAL_ABS, POSITION_REL, WORKGROUP, _gpu, _inputs

from bonevat.bake import BakeOptions, bake
from bonevat.decode import blend_poses, evaluate, evaluate_blend, pose_blend
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake
from bonevat.shaders import specialize
from bonevat.shaders.compute import (
    glsl_blend_kernel,
    glsl_kernel,
    hlsl_blend_kernel,
    hlsl_kernel,
    wgsl_blend_kernel,
    wgsl_kernel,
)

MODES = ("lbs", "matrix", "dqs")
LANGUAGES = ("wgsl", "glsl", "hlsl")
WEIGHTS = (0.0, 0.25, 0.5, 0.75, 1.0)
#: (asset, clip A, clip B): CesiumMan has one clip, faded against itself at another time.
PAIRS = {"CesiumMan": ("Anim_0", "Anim_0"), "Soldier": ("Idle", "Run")}
#: float32 rounding of a + (b − a) · 1 against b: half an ulp of the larger of |a|, |b − a| per
#: texel, which skinning carries into positions as a few ulps of the largest coordinate, bounded
#: (as for the GPU) by 1e-5 of the diagonal.
W1_REL = POSITION_REL


@pytest.fixture(scope="module")
def bakes(tmp_path_factory):
    root = tmp_path_factory.mktemp("crossfade-bakes")
    return {
        (name, mode): write_bake(bake(asset(name), BakeOptions(mode=mode)), root / f"{name}-{mode}")
        for name in PAIRS
        for mode in MODES
    }


def _diag(meta) -> np.ndarray:
    return np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])


def _times(files, ca, cb):
    """(t_a, t_b, loop): inside both clips, past both ends (looping wraps), past the end clamped."""
    da, db = files.meta["clips"][ca]["duration"], files.meta["clips"][cb]["duration"]
    return [
        (0.37 * da, 0.81 * db, True),
        (1.3 * da + 0.01, 2.6 * db + 0.01, True),
        (1.3 * da + 0.01, 0.5 * db, False),
    ]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", list(PAIRS))
def test_pose_blend_ends_are_the_two_clips(bakes, name, mode):
    """w = 0 is clip A's pose bit for bit; w = 1 is clip B's within float32 rounding of the lerp."""
    files = read_bake(bakes[name, mode])
    ca, cb = (files.clip_index(c) for c in PAIRS[name])
    diag = _diag(files.meta)
    for ta, tb, loop in _times(files, ca, cb):
        a, _ = evaluate(files, ca, ta, loop=loop)
        b, _ = evaluate(files, cb, tb, loop=loop)
        at0, _ = evaluate_blend(files, ca, ta, cb, tb, 0.0, loop=loop)
        at1, _ = evaluate_blend(files, ca, ta, cb, tb, 1.0, loop=loop)
        assert np.array_equal(at0, a)
        assert (np.linalg.norm(at1 - b, axis=1) / diag).max() <= W1_REL
        if (ca, ta) != (cb, tb):  # the blend is neither end in between
            half, _ = evaluate_blend(files, ca, ta, cb, tb, 0.5, loop=loop)
            assert (np.linalg.norm(half - a, axis=1) / diag).max() > 1e-3


@pytest.mark.parametrize("mode", ("lbs", "dqs"))
def test_pose_blend_takes_the_short_arc_whatever_the_stored_sign(bakes, mode):
    """q and −q (a dual quaternion and its negation) are one transform: negating every rotation of
    clip B in the texture leaves the cross-fade unchanged; a blend without the sign alignment
    (a plain lerp) would collapse where the signs oppose, which is shown to be far off."""
    files = read_bake(bakes["Soldier", mode])
    ca, cb = files.clip_index("Idle"), files.clip_index("Run")
    tex = files.texture
    a, b = tex.pose(ca, 0.4), tex.pose(cb, 0.3)
    k = slice(1, 2) if mode == "lbs" else slice(0, 2)
    b_neg = b.copy()
    b_neg[:, k] = -b_neg[:, k]
    for w in (0.25, 0.5, 0.75):
        same = blend_poses(mode, a, b, w)
        flipped = blend_poses(mode, a, b_neg, w)
        assert np.allclose(same, flipped, rtol=0, atol=4 * np.finfo(np.float32).eps)
        naive = a + (b_neg - a) * np.float32(w)
        assert np.abs(naive - same).max() > 0.1
    # and through the texture: the decoder and the shader read the negated texels
    x, y = tex.layout.address(
        tex.clips[cb].first_row + np.arange(tex.clips[cb].frames)[:, None, None],
        np.arange(tex.layout.bones)[None, :, None],
        np.arange(k.start, k.stop)[None, None, :],
    )
    before = pose_blend(tex, ca, 0.4, cb, 0.3, 0.5)
    tex.image[y, x] = -tex.image[y, x]
    after = pose_blend(tex, ca, 0.4, cb, 0.3, 0.5)
    assert np.allclose(before, after, rtol=0, atol=4 * np.finfo(np.float32).eps)


def _compile(language, meta, blend=True):
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    if language == "wgsl":
        return (wgsl_blend_kernel if blend else wgsl_kernel)(meta)
    if language == "glsl":
        return compile_glsl((glsl_blend_kernel if blend else glsl_kernel)(meta))
    return compile_hlsl((hlsl_blend_kernel if blend else hlsl_kernel)(meta), "main")


def _run(code, inputs, uniform, image):
    from bonevat.gpu.compute import run_compute

    count = len(inputs[0])
    return run_compute(
        code,
        "main",
        storage_in=inputs,
        storage_out=[((count, 4), np.float32)] * 3,
        uniform=uniform,
        texture=image,
        workgroups=-(-count // WORKGROUP),
    )


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", list(PAIRS))
def test_skin_blend_matches_the_decoder_on_lavapipe(bakes, name, mode):
    """bv_skin_blend in WGSL, GLSL and HLSL against evaluate_blend for w in {0, ¼, ½, ¾, 1}, inside
    the clips, past their ends looping and clamped; at w = 0 and 1 also against bv_skin of A / B
    run on the same driver."""
    _gpu()
    files = read_bake(bakes[name, mode])
    meta = files.meta
    inputs = _inputs(files)
    count = len(inputs[0])
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    diag = _diag(meta)
    has_normal = np.linalg.norm(inputs[1][:, :3], axis=1) > 0.5
    ca, cb = (files.clip_index(c) for c in PAIRS[name])
    for language in LANGUAGES:
        code, plain = _compile(language, meta), _compile(language, meta, blend=False)
        for ta, tb, loop in _times(files, ca, cb):
            ends = {}
            for clip, t in ((ca, ta), (cb, tb)):
                uniform = np.array([t, clip, float(loop), count], np.float32).tobytes()
                ends[clip, t] = _run(plain, inputs, uniform, image)[0][:, :3]
            for w in WEIGHTS:
                uniform = np.array([ta, ca, float(loop), count, tb, cb, w, 0.0], np.float32).tobytes()
                pos, nrm, _ = _run(code, inputs, uniform, image)
                want_p, want_n = evaluate_blend(files, ca, ta, cb, tb, w, loop=loop, normals=True)
                where = f"{language} {name} {mode} t_a={ta:.3f} t_b={tb:.3f} w={w} loop={loop}"
                rel = np.linalg.norm(pos[:, :3] - want_p, axis=1) / diag
                assert rel.max() <= POSITION_REL, (where, rel.max())
                assert np.abs(nrm[has_normal, :3] - want_n[has_normal]).max() <= NORMAL_ABS, where
                if w in (0.0, 1.0):
                    end = ends[(ca, ta) if w == 0.0 else (cb, tb)]
                    rel = np.linalg.norm(pos[:, :3] - end, axis=1) / diag
                    assert rel.max() <= POSITION_REL, (where, "vs bv_skin", rel.max())


GLSL_CALL = (
    "bv_skin_blend(position, normal, tangent.xyz, color, uv1, uv2, 0, 0.25, 1, 0.5, 0.3, true, p, n, t);"
)
HLSL_VERTEX = """
float4 main(float3 position : POSITION, float3 normal : NORMAL, float4 tangent : TANGENT,
            float4 color : COLOR0, float2 uv1 : TEXCOORD1, float2 uv2 : TEXCOORD2) : SV_Position
{
    float3 p, n, t;
    bv_skin_blend(BONES position, normal, tangent.xyz, color, uv1, uv2, 0, 0.25, 1, 0.5, 0.3, true, p, n, t);
    return float4(p + 0.0 * n, 1.0);
}
"""
WGSL_VERTEX = """
@vertex
fn vs(@location(0) position: vec3<f32>, @location(1) normal: vec3<f32>, @location(2) tangent: vec4<f32>,
      @location(3) color: vec4<f32>, @location(4) uv1: vec2<f32>, @location(5) uv2: vec2<f32>)
      -> @builtin(position) vec4<f32> {
    let s = bv_skin_blend(position, normal, tangent.xyz, color, uv1, uv2, 0, 0.25, 1, 0.5, 0.3, true);
    return vec4<f32>(s.position, 1.0);
}
"""


def _glsl_vertex(es: bool) -> str:
    names = ["vec3 position", "vec3 normal", "vec4 tangent", "vec4 color", "vec2 uv1", "vec2 uv2"]
    ins = "\n".join(f"{'' if es else f'layout(location = {i}) '}in {n};" for i, n in enumerate(names))
    out = "out vec3 v_normal;" if es else "layout(location = 0) out vec3 v_normal;"
    return (
        f"{ins}\n{out}\nvoid main() {{\n    vec3 p, n, t;\n    {GLSL_CALL}\n    v_normal = n;\n"
        "    gl_Position = vec4(p, 1.0);\n}\n"
    )


@pytest.mark.parametrize("mode", MODES)
def test_emitted_blend_compiles_as_engines_use_it(bakes, tmp_path, mode):
    """bv_skin_blend in the shipped files: a GLSL 4.50 and a GLSL ES 3.00 vertex stage (the latter
    also bottom-up as three.js holds the texture), HLSL with the texture global and as a parameter
    (BV_TEXTURE_PARAMETER, the engines' way), WGSL through wgpu's compiler."""
    _gpu()
    from bonevat.gpu.compute import compile_wgsl
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    meta = json.loads((bakes["Soldier", mode] / "bonevat.json").read_text())
    glsl = specialize("glsl", meta)
    vulkan = "#version 450\n#extension GL_EXT_samplerless_texture_functions : require\n"
    vulkan += "layout(set = 0, binding = 1) uniform texture2D bv_bones;\n"
    compile_glsl(vulkan + glsl + _glsl_vertex(es=False), stage="vert")
    es = "#version 300 es\nprecision highp float;\nprecision highp int;\nuniform highp sampler2D bv_bones;\n"
    es_file = tmp_path / "blend_es300.vert"
    for origin in ("", "#define BV_ROW_ORIGIN_TOP 0\n"):
        es_file.write_text(es + origin + glsl + _glsl_vertex(es=True))
        proc = subprocess.run(
            [shutil.which("glslangValidator"), str(es_file)], capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr
    hlsl = specialize("hlsl", meta)
    compile_hlsl(
        "Texture2D<float4> bv_bones : register(t1);\n" + hlsl + HLSL_VERTEX.replace("BONES ", ""),
        "main",
        stage="vert",
    )
    compile_hlsl(
        "#define BV_TEXTURE_PARAMETER 1\nTexture2D<float4> tex : register(t1);\n"
        + hlsl
        + HLSL_VERTEX.replace("BONES ", "tex, "),
        "main",
        stage="vert",
    )
    compile_wgsl(
        "@group(0) @binding(1) var bv_bones: texture_2d<f32>;\n" + specialize("wgsl", meta) + WGSL_VERTEX
    )


def test_eval_blend_writes_the_decoder_cross_fade(bakes, tmp_path, capsys):
    """``bonevat eval --blend B:tb:w`` writes evaluate_blend's positions; bad specs exit 2."""
    from bonevat.cli import main

    folder = bakes["Soldier", "lbs"]
    files = read_bake(folder)
    out = tmp_path / "blend.npy"
    code = main(
        ["eval", str(folder), "--clip", "Idle", "--time", "0.4", "--blend", "Run:1.1:0.25", "-o", str(out)]
    )
    assert code == 0, capsys.readouterr()
    want, _ = evaluate_blend(files, files.clip_index("Idle"), 0.4, files.clip_index("Run"), 1.1, 0.25)
    assert np.array_equal(np.load(out), want)
    plain, _ = evaluate(files, files.clip_index("Idle"), 0.4)
    assert not np.array_equal(np.load(out), plain)
    for bad in ("Run:1.1", "Run:x:0.5", "Run:0.5:1.5", "Jump:0.5:0.5"):
        code = main(["eval", str(folder), "--clip", "Idle", "--time", "0.4", "--blend", bad, "-o", str(out)])
        assert code == 2, bad
    capsys.readouterr()


def _two_clip_chain(tmp_path, theta: float):
    """Two joints along +y (1 apart), a vertex at x = 0.1 beside each, bound fully to it; clip
    'rest' holds every joint still, clip 'bent' holds the root rotated by theta about z."""
    from rigs import axis_angle, chain_rig

    b, nodes = chain_rig(2, clip=False)
    t = np.array([0.0, 1.0])
    b.animation("rest", [(nodes[0], "rotation", "LINEAR", t, axis_angle([0, 0, 1], [0.0, 0.0]))])
    b.animation("bent", [(nodes[0], "rotation", "LINEAR", t, axis_angle([0, 0, 1], [theta, theta]))])
    path = tmp_path / "two_clips.glb"
    path.write_bytes(b.glb())
    return path


#: The chain's figures in float32 (--precision float): a few ulps of coordinates ≤ 1.
CHAIN_ABS = 1e-5


@pytest.mark.parametrize("mode", MODES)
def test_verify_crossfade_measures_the_known_departure_of_a_mesh_space_blend(tmp_path, capsys, mode):
    """Halfway between the root at rest and rotated by θ, the rig (local slerp, composed) turns the
    whole chain by θ/2. The bake blends each bone in mesh space: lbs lerps the child's pivot along
    the chord, L(1 − cos θ/2) short of the arc; dqs blends the child's rotation about the root
    (a dual quaternion screw) and is exact; matrix lerps the rows, cos(θ/2)·R(θ/2), which shrinks
    each vertex v towards the origin by (1 − cos θ/2)|v|. The ends are exact."""
    from bonevat.verify import report_text, verify

    theta = 1.0
    src = _two_clip_chain(tmp_path, theta)
    out = write_bake(bake(src, BakeOptions(mode=mode, precision="float")), tmp_path / "bake")
    report = verify(out, crossfade=True)
    (pair,) = report.crossfade["pairs"]
    chord = 1.0 - np.cos(theta / 2)
    want = {"lbs": chord, "dqs": 0.0, "matrix": chord * np.hypot(1.0, 0.1)}[mode]  # diagonal = 1
    assert abs(pair["weights"]["0.5"]["max_rel_error"] - want) <= CHAIN_ABS, pair
    assert pair["ends"]["max_rel_error"] <= CHAIN_ABS
    assert "cross-fades" in report_text(report)
    # the command line: --crossfade adds the figures to --json, which verify leaves out otherwise
    from bonevat.cli import main

    assert main(["verify", str(out), "--crossfade", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["crossfade"]["pairs"][0]["weights"]["0.5"] == pair["weights"]["0.5"]
    assert main(["verify", str(out), "--json"]) == 0
    assert "crossfade" not in json.loads(capsys.readouterr().out)


def test_shader_stats_count_both_poses_fetches(bakes):
    """bv_skin_blend fetches, from compiled SPIR-V, each influence's texels once per blended frame of
    each of the two poses (the pivots are shader constants); docs/shader-stats.md holds the rows."""
    _gpu()
    from conftest import ROOT

    from bonevat.encode.layout import TEXEL_LAYOUTS
    from bonevat.shaders.stats import crossfade_stats

    metas = {m: json.loads((bakes["CesiumMan", m] / "bonevat.json").read_text()) for m in MODES}
    rows = crossfade_stats(metas)
    committed = (ROOT / "docs" / "shader-stats.md").read_text()
    assert len(rows) == 12
    for r in rows:
        spec = TEXEL_LAYOUTS[r["shader"].split()[1]]
        frames = 2 if r["interpolation"] else 1
        assert r["fetches"] == 4 * 2 * spec.texels_per_bone * frames, r
        line = (
            f"| {r['shader']} | {r['language']} | {'yes' if r['interpolation'] else 'no'} | {r['fetches']} |"
        )
        assert line in committed


FADE_PROBE = probe_wgsl("preview_fade_world(v, p_inst[2], view.params.x)")


def test_preview_fades_instances_from_idle_to_run(bakes, tmp_path):
    """``bonevat preview --fade Idle:Run:0.2:0.3``: the preview's own fade vertex function, for one
    instance, before, during and after the 0.3 s fade, against evaluate_blend with the weight ramp;
    and the command renders it."""
    _gpu()
    from bonevat.cli import main
    from bonevat.render.preview import crowd, fade_crowd, mesh_buffers, preview_wgsl

    folder = bakes["Soldier", "lbs"]
    files = read_bake(folder)
    meta = files.meta
    m = mesh_buffers(files)
    offsets, playback = crowd(meta, 9, seed=0)
    playback, fade = fade_crowd(meta, playback, ("Idle", "Run", 0.2, 0.3))
    k = 5
    inputs = probe_inputs(m, [offsets[k], playback[k], fade[k]])
    diag = max(item["diagonal"] for item in meta["meshes"]["items"])
    start, speed = float(playback[k, 1]), float(playback[k, 2])
    for scene_time, w in ((0.1, 0.0), (0.35, 0.5), (0.44, 0.8), (0.9, 1.0)):
        got = run_probe(
            preview_wgsl(meta) + FADE_PROBE, inputs, scene_time=scene_time, texture=bake_texture(files)
        )
        t = (scene_time - start) * speed
        want, _ = evaluate_blend(files, files.clip_index("Idle"), t, files.clip_index("Run"), t, w)
        assert np.abs(got - (want + offsets[k, :3])).max() / diag <= POSITION_REL, scene_time
    out = tmp_path / "fade.png"
    args = ["preview", str(folder), "-o", str(out), "--count", "4", "--size", "96x64", "--time", "0.35"]
    assert main([*args, "--fade", "Idle:Run:0.2:0.3"]) == 0 and out.stat().st_size > 0
    assert main([*args, "--fade", "Idle:Run:0.2"]) == 2
    assert main([*args, "--fade", "Idle:Jump:0.2:0.3"]) == 2
