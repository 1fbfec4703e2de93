"""Cross-fades blended in joint space (issue 22): the decoder's joint_pose_blend is the
specification — every bone's parent-relative transform, derived from the two clips' decoded
poses, blended (rotation slerp, stretch and translation lerp) and composed down the hierarchy —
and verify measures it against the rig blended joint by joint (bonevat.verify_crossfade)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import asset
from preview_probe import probe_inputs, probe_wgsl, run_probe

from bonevat.bake import BakeOptions, bake
from bonevat.decode import (
    BoneTexture,
    evaluate,
    evaluate_blend,
    joint_pose_blend,
    joint_skeleton,
    pose_affines,
    require_same_skeleton,
)
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake
from bonevat.verify_crossfade import crossfade_report

MODES = ("lbs", "matrix", "dqs")
#: float64: the locals compose back to the worlds they came from up to float64 rounding of a few
#: products per level of a ≤ 12-deep hierarchy (~1e-15 each, coordinates ≤ 1 scaled by the bind):
#: far below any encoding step.
EXACT64 = 1e-12
#: float32, relative to the diagonal: each of the 2·depth + 3 affine products and inverses of the
#: walk (worlds, locals, their recomposition, bind⁻¹, the re-encoding) rounds by a few ulps of the
#: largest coordinate (≤ the diagonal): 4 ulps × (2·10 + 3) for Soldier's depth 10, ~1.1e-5.
ENDS32 = 4 * np.finfo(np.float32).eps * (2 * 10 + 3)
#: The frame budget of issue 22: max ≤ 2e-3, p99 ≤ 5e-4 of the diagonal.
BUDGET_MAX, BUDGET_P99 = 2e-3, 5e-4


@pytest.fixture(scope="module")
def bakes(tmp_path_factory):
    root = tmp_path_factory.mktemp("jointfade-bakes")
    out = {
        ("CesiumMan", m): write_bake(bake(asset("CesiumMan"), BakeOptions(mode=m)), root / m) for m in MODES
    }
    out["Soldier", "lbs"] = write_bake(bake(asset("Soldier"), BakeOptions(mode="lbs")), root / "soldier")
    return out


def _diag(meta) -> np.ndarray:
    return np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])


@pytest.mark.parametrize("key", [("CesiumMan", m) for m in MODES] + [("Soldier", "lbs")])
def test_joint_blend_ends_are_each_clips_own_pose(bakes, key):
    """w = 0 gives clip A's decoded pose, w = 1 clip B's: in float64 the deltas agree to float64
    rounding (the derived locals compose back to the worlds exactly); in float32 the skinned
    positions agree with ``evaluate`` of each clip within float32 rounding of the walk, looping
    and clamped, inside and past the clips' ends. In between the pose is neither end."""
    files = read_bake(bakes[key])
    skeleton = joint_skeleton(files.meta)
    tex = files.texture
    ca, cb = 0, len(files.meta["clips"]) - 1
    da, db = (files.meta["clips"][c]["duration"] for c in (ca, cb))
    t64 = BoneTexture(tex.image.astype(np.float64), tex.layout, tex.clips)
    diag = _diag(files.meta)
    for ta, tb, loop in (
        (0.37 * da, 0.81 * db, True),
        (1.3 * da + 0.01, 2.6 * db, True),
        (1.3 * da, 0.5 * db, False),
    ):
        for w, (clip, t) in ((0.0, (ca, ta)), (1.0, (cb, tb))):
            got = joint_pose_blend(t64, skeleton, ca, ta, cb, tb, w, loop=loop)
            want = t64.pose(clip, t, loop=loop)
            mode = tex.layout.mode
            gap = np.abs(pose_affines(mode, got, t64.pivots) - pose_affines(mode, want, t64.pivots)).max()
            assert gap <= EXACT64, (key, w, gap)
            pos, _ = evaluate_blend(files, ca, ta, cb, tb, w, loop=loop, space="joint")
            end, _ = evaluate(files, clip, t, loop=loop)
            rel = np.linalg.norm(pos - end, axis=1) / diag
            assert rel.max() <= ENDS32, (key, w, rel.max())
        half, _ = evaluate_blend(files, ca, ta, cb, tb, 0.5, loop=loop, space="joint")
        a, _ = evaluate(files, ca, ta, loop=loop)
        assert (np.linalg.norm(half - a, axis=1) / diag).max() > 1e-3


def _bent_chain(tmp_path, theta: float):
    """Three joints along +y; clip 'rest' holds them still, clip 'bent' turns the root by θ about z
    and the middle joint by −θ/2 about x: the child's mesh-space motion is a composition."""
    from rigs import axis_angle, chain_rig

    b, nodes = chain_rig(3, clip=False)
    t = np.array([0.0, 1.0])
    b.animation("rest", [(nodes[0], "rotation", "LINEAR", t, axis_angle([0, 0, 1], [0.0, 0.0]))])
    b.animation(
        "bent",
        [
            (nodes[0], "rotation", "LINEAR", t, axis_angle([0, 0, 1], [theta, theta])),
            (nodes[1], "rotation", "LINEAR", t, axis_angle([1, 0, 0], [-theta / 2, -theta / 2])),
        ],
    )
    path = tmp_path / "bent_chain.glb"
    path.write_bytes(b.glb())
    return path


#: --precision float: the chain's figures are a few float32 ulps of coordinates ≤ 2.
CHAIN_ABS = 1e-5


@pytest.mark.parametrize("mode", MODES)
def test_joint_blend_matches_the_rig_on_a_bent_chain(tmp_path, mode):
    """The rig's fade slerps each joint's local rotation and composes; the joint-space blend does
    the same from the decoded poses, so on a float bake of a chain it meets the rig to float32
    rounding at every weight, in every mode (matrix too: its locals are rotations, which the
    column-normalised split recovers exactly), where the mesh-space blend departs by percent."""
    from bonevat.verify import report_text, verify

    out = write_bake(
        bake(_bent_chain(tmp_path, 1.0), BakeOptions(mode=mode, precision="float")), tmp_path / "b"
    )
    report = verify(out, crossfade=True)
    (pair,) = report.crossfade["pairs"]
    for w in ("0.25", "0.5", "0.75"):
        assert pair["joint"][w]["max_rel_error"] <= CHAIN_ABS, (w, pair["joint"])
    assert pair["joint_ends"]["max_rel_error"] <= CHAIN_ABS
    if mode != "dqs":  # dqs's screw blend of the child happens to be nearly right here too
        assert pair["weights"]["0.5"]["max_rel_error"] > 1e-2
    assert " joint " in report_text(report)


def test_joint_fade_meets_the_frame_budget_on_soldier(bakes):
    """Soldier (lbs), Idle→Run and Run→Walk (bake order) at w ∈ {¼, ½, ¾}, against the rig blended
    joint by joint: within issue 22's frame budget (max ≤ 2e-3, p99 ≤ 5e-4 of the diagonal); the
    mesh-space fade of the same poses misses it by far (the reference tells them apart)."""
    figures = crossfade_report(bakes["Soldier", "lbs"], phases=4)
    pairs = {(p["a"], p["b"]): p for p in figures["pairs"]}
    for key in (("Idle", "Run"), ("Run", "Walk")):
        p = pairs[key]
        for w, f in p["joint"].items():
            assert f["max_rel_error"] <= BUDGET_MAX and f["p99_rel_error"] <= BUDGET_P99, (key, w, f)
            assert p["weights"][w]["max_rel_error"] > 10 * BUDGET_MAX, (key, w)


def test_joint_fade_refuses_bad_input(bakes):
    """A weight outside [0, 1], a bake without bones[].bind, a vertex bake, two skeletons that
    differ, an unknown space: one ValueError naming the problem, no pose."""
    files = read_bake(bakes["CesiumMan", "lbs"])
    skeleton = joint_skeleton(files.meta)
    for w in (-0.1, 1.5):
        with pytest.raises(ValueError, match=r"weight must lie in \[0, 1\]"):
            joint_pose_blend(files.texture, skeleton, 0, 0.1, 0, 0.2, w)
        with pytest.raises(ValueError, match=r"weight must lie in \[0, 1\]"):
            evaluate_blend(files, 0, 0.1, 0, 0.2, w, space="joint")
    old = copy.deepcopy(files.meta)
    for b in old["bones"]:
        del b["bind"]
    with pytest.raises(ValueError, match="bake it again"):
        joint_skeleton(old)
    with pytest.raises(ValueError, match="vertex-VAT"):
        joint_skeleton({**files.meta, "mode": "vertex"})
    other = copy.deepcopy(files.meta)
    other["bones"][3]["name"] = "elsewhere"
    with pytest.raises(ValueError, match="skeletons differ"):
        require_same_skeleton(skeleton, joint_skeleton(other))
    other = copy.deepcopy(files.meta)
    other["bones"][3]["parent"] = 0
    with pytest.raises(ValueError, match="skeletons differ"):
        require_same_skeleton(skeleton, joint_skeleton(other))
    require_same_skeleton(skeleton, joint_skeleton(files.meta))
    longer = copy.deepcopy(files.meta)
    longer["bones"] += copy.deepcopy(longer["bones"][-2:])
    with pytest.raises(ValueError, match="the skeleton has 21 bones, the bone texture 19 slots"):
        joint_pose_blend(files.texture, joint_skeleton(longer), 0, 0.1, 0, 0.2, 0.5)
    with pytest.raises(ValueError, match="'mesh' or 'joint'"):
        evaluate_blend(files, 0, 0.1, 0, 0.2, 0.5, space="world")


#: w ∈ {0, ¼, ½, ¾, 1}, each inside both clips, past their ends looping, and past A's end clamped.
GPU_WEIGHTS = (0.0, 0.25, 0.5, 0.75, 1.0)


def _fades(files, ca, cb):
    """(t_a, t_b, loop, w) of every slot of the parity dispatch."""
    da, db = (files.meta["clips"][c]["duration"] for c in (ca, cb))
    times = (
        (0.37 * da, 0.81 * db, True),
        (1.3 * da + 0.01, 2.6 * db + 0.01, True),
        (1.3 * da + 0.01, 0.5 * db, False),
    )
    return [(ta, tb, loop, w) for ta, tb, loop in times for w in GPU_WEIGHTS]


def _pose_rows(language, files, ca, cb, fades):
    """The pose pass of ``language`` on the driver: every fade one slot, one dispatch."""
    from bonevat.decode import skeleton_table
    from bonevat.gpu.compute import run_compute
    from bonevat.gpu.spirv import compile_hlsl
    from bonevat.shaders.compute import pose_pass_shader

    meta = files.meta
    code = pose_pass_shader(language, meta)
    if language == "hlsl":
        code = compile_hlsl(code, "bv_pose_pass")
    table = skeleton_table(joint_skeleton(meta)).reshape(-1, 4)
    slots = np.array([[[ca, ta, cb, tb], [w, float(loop), 0, 0]] for ta, tb, loop, w in fades], np.float32)
    joints, texels = len(meta["bones"]), files.texture.layout.texels_per_bone
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    (rows,) = run_compute(
        code,
        "bv_pose_pass",
        storage_in=[table, slots.reshape(-1, 4)],
        storage_out=[((len(fades) * joints * texels, 4), np.float32)],
        texture=image,
        workgroups=-(-len(fades) * joints // 64),
    )
    return rows, image


@pytest.mark.parametrize(
    "key, language",
    [(("CesiumMan", m), lang) for m in MODES for lang in ("wgsl", "glsl", "hlsl")]
    + [(("Soldier", "lbs"), "wgsl")],
)
def test_pose_pass_and_skin_pose_match_the_decoder_on_lavapipe(bakes, key, language):
    """bv_pose_pass (WGSL; HLSL through SPIR-V) then bv_skin_pose (WGSL, GLSL, HLSL; GLSL reads the
    WGSL pass's rows, as a texture: its own pass, bv_pose_fragment, is bonevat-three's) against
    evaluate_blend(space="joint") at w ∈ {0, ¼, ½, ¾, 1}, inside the clips, past their ends looping
    and clamped: within 1e-5 of the diagonal (test_shaders' POSITION_REL: a few float32 ulps of the
    coordinates; the pass's ~40 float32 operations per level carry ~1e-7 relative each, ≤ 10
    levels deep). At w = 0 and 1 also against the decoder's own clip (evaluate)."""
    from test_shaders import NORMAL_ABS, POSITION_REL, _gpu, _inputs

    from bonevat.gpu.compute import run_compute
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl
    from bonevat.shaders.compute import glsl_pose_kernel, hlsl_pose_kernel, wgsl_pose_kernel

    _gpu()
    files = read_bake(bakes[key])
    ca, cb = 0, len(files.meta["clips"]) - 1
    fades = _fades(files, ca, cb)
    inputs = _inputs(files)
    count = len(inputs[0])
    diag = _diag(files.meta)
    has_normal = np.linalg.norm(inputs[1][:, :3], axis=1) > 0.5
    rows, image = _pose_rows("wgsl" if language == "glsl" else language, files, ca, cb, fades)
    slots = len(fades)
    storage, texture = [*inputs, rows], image
    if language == "wgsl":
        skin = wgsl_pose_kernel(files.meta)
    elif language == "hlsl":
        skin = compile_hlsl(hlsl_pose_kernel(files.meta), "main")
    else:  # the rows as the kernel's one texture, which bv_skin_pose reads as bv_pose
        skin = compile_glsl(glsl_pose_kernel(files.meta))
        storage, texture = inputs, rows.reshape(slots, -1, 4)
    out = run_compute(
        skin,
        "main",
        storage_in=storage,
        storage_out=[((slots, count, 4), np.float32)] * 3,
        uniform=np.array([slots, 0, 0, count], np.float32).tobytes(),
        texture=texture,
        workgroups=-(-slots * count // 64),
    )
    for slot, (ta, tb, loop, w) in enumerate(fades):
        pos, nrm = out[0][slot], out[1][slot]
        want_p, want_n = evaluate_blend(files, ca, ta, cb, tb, w, loop=loop, normals=True, space="joint")
        where = f"{language} {key} t_a={ta:.3f} t_b={tb:.3f} w={w} loop={loop}"
        rel = np.linalg.norm(pos[:, :3] - want_p, axis=1) / diag
        assert rel.max() <= POSITION_REL, (where, rel.max())
        assert np.abs(nrm[has_normal, :3] - want_n[has_normal]).max() <= NORMAL_ABS, where
        if w in (0.0, 1.0):
            end, _ = evaluate(files, ca if w == 0 else cb, ta if w == 0 else tb, loop=loop)
            assert (np.linalg.norm(pos[:, :3] - end, axis=1) / diag).max() <= POSITION_REL, where


POSE_PROBE = probe_wgsl("preview_pose_world(v, 0)", first_binding=3)


def test_preview_fades_in_joint_space(bakes, tmp_path):
    """``bonevat preview --fade Idle:Run:0.2:0.3``: joint space by default on a bake with bind
    matrices. One instance mid-fade: the preview's fade parameters (fade_slots), the bake's pass and
    the preview's own vs_pose skinning (preview_pose_world) against evaluate_blend(space="joint")
    with the weight ramp, within 1e-5 of the diagonal; before and after the fade no instance is
    mid-fade (the pass does not run; vs_fade draws A or B). The command renders joint and mesh."""
    from test_shaders import POSITION_REL, _gpu

    from bonevat.cli import main
    from bonevat.gpu.compute import run_compute
    from bonevat.render.preview import crowd, fade_crowd, fade_slots, fade_space, mesh_buffers, preview_wgsl

    _gpu()
    folder = bakes["Soldier", "lbs"]
    files = read_bake(folder)
    meta = files.meta
    assert fade_space(meta, None) == "joint"
    m = mesh_buffers(files)
    offsets, playback = crowd(meta, 9, seed=0)
    playback, fade = fade_crowd(meta, playback, ("Idle", "Run", 0.2, 0.3))
    k = 5
    inputs = probe_inputs(m, [offsets[k], playback[k]])
    diag = max(item["diagonal"] for item in meta["meshes"]["items"])
    start, speed = float(playback[k, 1]), float(playback[k, 2])
    assert not fade_slots(playback, fade, 0.1)[1].any() and not fade_slots(playback, fade, 0.6)[1].any()
    from bonevat.decode import skeleton_table
    from bonevat.shaders.compute import pose_pass_shader

    image = files.texture.image.astype(np.float32)
    table = skeleton_table(joint_skeleton(meta)).reshape(-1, 4)
    for scene_time, w in ((0.35, 0.5), (0.44, 0.8)):
        slots, fading = fade_slots(playback, fade, scene_time)
        assert fading.all()
        (rows,) = run_compute(
            pose_pass_shader("wgsl", meta),
            "bv_pose_pass",
            storage_in=[table, slots[k]],
            storage_out=[((len(meta["bones"]) * 2, 4), np.float32)],
            texture=image,
            workgroups=1,
        )
        got = run_probe(preview_wgsl(meta, joint=True) + POSE_PROBE, inputs, texture=image, before=[rows])
        t = (scene_time - start) * speed
        want, _ = evaluate_blend(
            files, files.clip_index("Idle"), t, files.clip_index("Run"), t, w, space="joint"
        )
        assert np.abs(got - (want + offsets[k, :3])).max() / diag <= POSITION_REL, scene_time
    args = [
        "preview",
        str(folder),
        "--count",
        "4",
        "--size",
        "96x64",
        "--time",
        "0.35",
        "--fade",
        "Idle:Run:0.2:0.3",
    ]
    joint, mesh = tmp_path / "joint.png", tmp_path / "mesh.png"
    assert main([*args, "-o", str(joint)]) == 0
    assert main([*args, "-o", str(mesh), "--fade-space", "mesh"]) == 0
    assert joint.read_bytes() != mesh.read_bytes()
    assert main([*args, "-o", str(mesh), "--fade-space", "world"]) == 2


@pytest.mark.parametrize("mode", MODES)
def test_skin_pose_compiles_in_vertex_stages(bakes, tmp_path, mode):
    """bv_skin_pose where engines call it: a GLSL ES 3.00 vertex stage (WebGL2, the pose rows a
    sampler2D), a GLSL 4.50 one, an HLSL vertex shader (the rows a StructuredBuffer) and a WGSL one
    (a read-only storage buffer); the HLSL pass compiles as a compute shader."""
    import shutil
    import subprocess

    from test_shaders import _gpu

    from bonevat.gpu.compute import compile_wgsl
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl
    from bonevat.shaders import specialize

    _gpu()
    meta = read_bake(bakes["CesiumMan", mode]).meta
    call = "bv_skin_pose(position, normal, tangent.xyz, color, uv1, uv2, 3, p, n, t);"
    names = ["vec3 position", "vec3 normal", "vec4 tangent", "vec4 color", "vec2 uv1", "vec2 uv2"]
    body = f"void main() {{\n    vec3 p, n, t;\n    {call}\n    gl_Position = vec4(p + 0.0 * n, 1.0);\n}}\n"
    glsl = specialize("glsl", meta, joint="draw")
    # the shipped bonevat.glsl carries it too, behind BV_JOINT_POSE
    shipped = "#define BV_JOINT_POSE 1\n" + specialize("glsl", meta)
    assert "bv_skin_pose" in shipped
    for lib in (glsl, shipped):
        es = "#version 300 es\nprecision highp float;\nprecision highp int;\n"
        es += (
            "uniform highp sampler2D bv_bones;\nuniform highp sampler2D bv_pose;\n"
            + lib
            + "\n".join(f"in {n};" for n in names)
            + "\n"
            + body
        )
        path = tmp_path / "pose_es300.vert"
        path.write_text(es)
        proc = subprocess.run([shutil.which("glslangValidator"), str(path)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    vulkan = "#version 450\n#extension GL_EXT_samplerless_texture_functions : require\n"
    vulkan += "layout(set = 0, binding = 1) uniform texture2D bv_bones;\n"
    vulkan += "layout(set = 0, binding = 2) uniform texture2D bv_pose;\n" + glsl
    vulkan += "\n".join(f"layout(location = {i}) in {n};" for i, n in enumerate(names)) + "\n" + body
    compile_glsl(vulkan, stage="vert")
    main = """
float4 main(float3 position : POSITION, float3 normal : NORMAL, float4 tangent : TANGENT,
            float4 color : COLOR0, float2 uv1 : TEXCOORD1, float2 uv2 : TEXCOORD2) : SV_Position
{
    float3 p, n, t;
    bv_skin_pose(position, normal, tangent.xyz, color, uv1, uv2, 3, p, n, t);
    return float4(p + 0.0 * n, 1.0);
}
"""
    head = "Texture2D<float4> bv_bones : register(t1);\nStructuredBuffer<float4> bv_pose : register(t2);\n"
    for lib in (
        specialize("hlsl", meta, joint="draw"),
        "#define BV_JOINT_POSE 1\n" + specialize("hlsl", meta),
    ):
        compile_hlsl(head + lib + main, "main", stage="vert")
    compile_hlsl(specialize("hlsl", meta, joint="pass"), "bv_pose_pass")
    wgsl = "@group(0) @binding(1) var bv_bones: texture_2d<f32>;\n"
    wgsl += "@group(0) @binding(2) var<storage, read> bv_pose: array<vec4<f32>>;\n" + specialize(
        "wgsl", meta, joint="draw"
    )
    wgsl += """
@vertex
fn vs(@location(0) position: vec3<f32>, @location(1) normal: vec3<f32>, @location(2) tangent: vec4<f32>,
      @location(3) color: vec4<f32>, @location(4) uv1: vec2<f32>, @location(5) uv2: vec2<f32>)
      -> @builtin(position) vec4<f32> {
    return vec4<f32>(bv_skin_pose(position, normal, tangent.xyz, color, uv1, uv2, 3).position, 1.0);
}
"""
    compile_wgsl(wgsl)


def test_shader_stats_count_the_pose_reads_and_the_pass(bakes):
    """bv_skin_pose fetches one texel per influence and texel (4 × texels_per_bone, GLSL; HLSL reads
    a StructuredBuffer: no texel fetch); the pass's compiled code fetches, per world G decoded,
    texels_per_bone × frames texels plus the pivot (lbs, matrix), for the bone's two worlds and the
    ancestor loop's two, plus the final pivot; docs/shader-stats.md holds the rows."""
    from conftest import ROOT
    from test_shaders import _gpu

    from bonevat.shaders.stats import joint_stats

    _gpu()
    metas = {m: read_bake(bakes["CesiumMan", m]).meta for m in MODES}
    rows = joint_stats(metas)
    committed = (ROOT / "docs" / "shader-stats.md").read_text()
    assert len(rows) == 12
    for r in rows:
        mode = r["shader"].split()[1]
        texels = {"lbs": 2, "matrix": 3, "dqs": 2}[mode]
        pivot = 0 if mode == "dqs" else 1
        if "bv_skin_pose" in r["shader"]:
            assert r["fetches"] == (4 * texels if r["language"] == "GLSL" else 0), r
        else:
            world = texels * (2 if r["interpolation"] else 1) + pivot
            assert r["fetches"] == 4 * world + pivot, r
        yes = "yes" if r["interpolation"] else "no"
        assert f"| {r['shader']} | {r['language']} | {yes} | {r['fetches']} |" in committed, r


def test_eval_blend_space_joint_writes_the_joint_space_fade(bakes, tmp_path, capsys):
    """``bonevat eval --blend B:tb:w --blend-space joint`` writes evaluate_blend(space="joint"); a
    bake without bones[].bind asked for it exits 2 with one line naming the bake."""
    import json
    import shutil

    from bonevat.cli import main

    folder = bakes["CesiumMan", "lbs"]
    files = read_bake(folder)
    out = tmp_path / "joint.npy"
    args = [
        "eval",
        str(folder),
        "--clip",
        "Anim_0",
        "--time",
        "0.4",
        "--blend",
        "Anim_0:1.1:0.25",
        "-o",
        str(out),
    ]
    assert main([*args, "--blend-space", "joint"]) == 0
    want, _ = evaluate_blend(files, 0, 0.4, 0, 1.1, 0.25, space="joint")
    assert np.array_equal(np.load(out), want)
    old = tmp_path / "old"
    shutil.copytree(folder, old)
    meta = json.loads((old / "bonevat.json").read_text())
    for b in meta["bones"]:
        del b["bind"]
    (old / "bonevat.json").write_text(json.dumps(meta))
    capsys.readouterr()
    args[1] = str(old)
    assert main([*args, "--blend-space", "joint"]) == 2
    err = capsys.readouterr().err
    assert "bake it again" in err and "Traceback" not in err
    assert main(args) == 0  # the mesh-space fade needs no bind matrices
