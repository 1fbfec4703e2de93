"""Root motion: ``--root-motion extract`` takes the root's ground travel and heading out of the
bones into a per-clip curve; the decoder adds it back; every shader language reads it as the
decoder does; a walker travelling 100 m bakes at float16 once its travel is extracted."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import asset
from rigs import axis_angle, strip_mesh

from bonevat.bake import BakeOptions, bake
from bonevat.decode import evaluate, evaluate_root_motion, root_loops, root_motion
from bonevat.io.bake_reader import read_bake
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.output import write_bake

#: the walker: 4 s, one stride cycle a second, 25 m/s forward (+z) so the hips end 100 m away,
#: swaying 5 cm sideways and ±0.1 rad in heading within each cycle
WALK_SECONDS, WALK_SPEED = 4.0, 25.0


def walker_rig(speed: float = WALK_SPEED, turn: float = 0.0) -> GltfBuilder:
    """Hips (the root, 1 m up) with two legs swinging ±0.5 rad about x and a torso strip above.
    The hips travel ``speed`` m/s along +z and turn ``turn`` rad/s about +y, keyed at 30 fps."""
    b = GltfBuilder()
    hips = b.node("hips", None, translation=[0, 1, 0])
    legs = [b.node(f"leg{i}", hips, translation=[x, 0, 0]) for i, x in enumerate((-0.15, 0.15))]
    torso = b.node("torso", hips, translation=[0, 0.1, 0])
    joints = [hips, *legs, torso]
    # vertices: each leg a strip from the hip down 0.9 m, the torso from 1.1 m up 0.7 m, 8 each
    pos, jnt = [], []
    s = np.linspace(0.0, 1.0, 8)
    for j, x in ((1, -0.15), (2, 0.15)):
        pos += [np.stack([np.full(8, x), 1.0 - 0.9 * s, 0.05 * s], 1)]
        jnt += [np.full(8, j)]
    pos += [np.stack([0.1 * np.sin(6 * s), 1.1 + 0.7 * s, 0.05 * np.cos(6 * s)], 1)]
    jnt += [np.full(8, 3)]
    pos, jnt = np.concatenate(pos), np.concatenate(jnt)
    joints4 = np.zeros((len(pos), 4), int)
    joints4[:, 0] = jnt
    weights4 = np.zeros((len(pos), 4))
    weights4[:, 0] = 1.0
    mesh = b.mesh("walker", [strip_mesh(b, joints4, weights4, pos)])
    b.node("walker", mesh=mesh, skin=0)
    bind = np.repeat(np.eye(4)[None], 4, 0)
    bind[0, :3, 3] = [0, 1, 0]
    bind[1, :3, 3] = [-0.15, 1, 0]
    bind[2, :3, 3] = [0.15, 1, 0]
    bind[3, :3, 3] = [0, 1.1, 0]
    b.skin(joints, np.linalg.inv(bind))
    t = np.linspace(0.0, WALK_SECONDS, int(30 * WALK_SECONDS) + 1)
    phase = 2 * np.pi * t
    hips_t = np.stack([0.05 * np.sin(phase), 1.0 + 0.03 * np.cos(2 * phase), speed * t], 1)
    hips_r = axis_angle([0, 1, 0], 0.1 * np.sin(phase) + turn * t)
    swing = 0.5 * np.sin(phase)
    b.animation(
        "walk",
        [
            (hips, "translation", "LINEAR", t, hips_t),
            (hips, "rotation", "LINEAR", t, hips_r),
            (legs[0], "rotation", "LINEAR", t, axis_angle([1, 0, 0], swing)),
            (legs[1], "rotation", "LINEAR", t, axis_angle([1, 0, 0], -swing)),
        ],
    )
    return b


@pytest.fixture(scope="module")
def walker(tmp_path_factory):
    path = tmp_path_factory.mktemp("walker") / "walker.glb"
    path.write_bytes(walker_rig().glb())
    return path


def _bake(tmp_path, source, name, **opts):
    return read_bake(write_bake(bake(source, BakeOptions(**opts)), tmp_path / name))


def test_a_walker_travelling_100_m_bakes_at_float16_once_its_travel_is_extracted(walker):
    """--precision auto: with keep the hips' translations reach 100 m, where float16's step is
    1/16 m, so auto falls back to float32; with extract the texels hold the walker in place and the
    curve only its residual from the constant-velocity ramp, so float16 is within tolerance."""
    keep = bake(walker, BakeOptions(root_motion="keep"))
    extract = bake(walker, BakeOptions(root_motion="extract"))
    default = bake(walker, BakeOptions())
    assert keep.precision == "float" and any(w.code == "precision-auto" for w in keep.warnings)
    assert extract.precision == "half" and not extract.warnings
    assert default.precision == "half" and default.root_bone == extract.root_bone == 0
    (clip,) = extract.clips
    np.testing.assert_allclose(clip.root_displacement, [0.0, 100.0, 0.0], atol=1e-9)
    assert clip.closed  # in place, the last pose repeats the first: the loop has no extra interval
    assert not keep.clips[0].closed and keep.clips[0].root_displacement is None
    # what float16 does to the in-place texels is within the bake's budget: 1e-3 of the diagonal
    assert extract.texture_drift <= 1e-3 * extract.diagonals.min()


def test_extract_leaves_a_clip_without_travel_unchanged(tmp_path):
    """The chain rig bends about z with its root fixed: R ≡ identity, so extract's bone texels are
    keep's bit for bit, the curve is zero, and auto keeps (no slot). A planted travel breaks it."""
    from rigs import chain_rig

    src = tmp_path / "chain.glb"
    src.write_bytes(chain_rig(3)[0].glb())
    keep = bake(src, BakeOptions(root_motion="keep"))
    ext = bake(src, BakeOptions(root_motion="extract"))
    auto = bake(src, BakeOptions())
    assert auto.root_bone is None and auto.layout.bones == keep.layout.bones == 3
    assert ext.layout.bones == 4
    bones = np.arange(3)
    for row in range(keep.layout.rows):
        for k in range(keep.layout.texels_per_bone):
            xk, yk = keep.layout.address(row, bones, k)
            xe, ye = ext.layout.address(row, bones, k)
            assert np.array_equal(keep.image[yk, xk], ext.image[ye, xe])
    np.testing.assert_array_equal(ext.clips[0].root_displacement, 0.0)
    # the same rig with its root sliding 1 m along x: the bones change, the curve carries it
    b, nodes = chain_rig(3)
    b.animation(
        "slide", [(nodes[0], "translation", "LINEAR", np.array([0.0, 1.0]), np.array([[0, 0, 0], [1, 0, 0]]))]
    )
    src.write_bytes(b.glb())
    slid = bake(src, BakeOptions(root_motion="extract", clips=("slide",)))
    np.testing.assert_allclose(slid.clips[0].root_displacement, [1.0, 0.0, 0.0], atol=1e-6)
    assert bake(src, BakeOptions(clips=("slide",))).root_bone == 0


def test_the_shared_assets_are_in_place_so_auto_keeps_their_bakes():
    """No clip of tests/assets travels (their roots end within 2 mm and 0.6° of where they start), so
    the default leaves every existing bake's texels and layout as they were."""
    from bonevat.combine import combine
    from bonevat.rootmotion import root_bone, root_params, travels
    from bonevat.sample import frame_grid, sample_deltas

    for name in ("CesiumMan", "Soldier", "RobotExpressive", "RiggedSimple"):
        ch = combine([asset(name)])
        sk = ch.skeleton
        root = root_bone(sk.parents)
        for clip in ch.scene.clips:
            d = sample_deltas(ch, clip, frame_grid(clip, 30.0).times)
            params = root_params(d[:, root], sk.pivots[root])
            assert not travels(params, 1.0), (name, clip.name, params[-1])


def test_the_decoder_adds_the_curve_back_to_the_motion_keep_bakes(tmp_path, walker):
    """At every sampled frame the extract bake with its curve added back is the keep bake's motion:
    they differ by what each texture's rounding moves (the bakes' texture_drift), the float16 curve
    residual, and float32's rounding of coordinates near 100 m."""
    keep = _bake(tmp_path, walker, "keep", root_motion="keep")
    ext = _bake(tmp_path, walker, "extract", root_motion="extract")
    rows = ext.texture.clips[0]
    # float16 rounding of the residual: half a step of its largest value, turned over the walker's
    # 1 m radius; float32: a few ulps of the largest coordinate (100 m)
    slot = ext.meta["root_motion"]["slot"]
    e = np.stack([ext.texture.frame_texels(0, f)[slot, 0, :3] for f in range(rows.frames)])
    half = float(np.abs(e).max()) * 2.0**-11
    budget = (
        keep.meta["accuracy"]["texture_drift"]
        + ext.meta["accuracy"]["texture_drift"]
        + 2 * half * (1 + 1.0)
        + 8 * float(np.spacing(np.float32(100.0)))
    )
    worst = 0.0
    for f in range(rows.frames):
        t = f / rows.rate
        a, _ = evaluate(keep, 0, t, loop=False)
        b, _ = evaluate_root_motion(ext, 0, t, loop=False)
        worst = max(worst, float(np.linalg.norm(a - b, axis=1).max()))
        if f == rows.frames // 2:  # the in-place texels alone are 50 m behind
            c, _ = evaluate(ext, 0, t, loop=False)
            assert np.linalg.norm(a - c, axis=1).max() > 49.0
    assert worst <= budget, (worst, budget)


def test_a_looping_walker_keeps_walking_without_a_snap(tmp_path, walker):
    """Looping, the curve ends a loop at the displacement and the next loop starts there: the
    vertices move on at the walking speed across the seam. The keep bake snaps 100 m back."""
    ext = _bake(tmp_path, walker, "extract", root_motion="extract")
    keep = _bake(tmp_path, walker, "keep", root_motion="keep")
    period = ext.texture.clips[0].period
    dt = 0.25 / 30.0
    before, _ = evaluate_root_motion(ext, 0, period - dt, loop=True)
    after, _ = evaluate_root_motion(ext, 0, period + dt, loop=True)
    step = np.linalg.norm(after - before, axis=1).max()
    # 2 dt at 25 m/s, plus the legs' swing (≤ 0.5 rad·2π/s over 0.9 m), plus rounding near 100 m
    assert step <= 2 * dt * (WALK_SPEED + 0.5 * 2 * np.pi * 0.9) + 1e-3, step
    assert np.allclose(root_loops([0.0, 100.0, 0.0], 3), [0.0, 300.0, 0.0])
    far, _ = evaluate_root_motion(ext, 0, 3 * period + 0.5, loop=True)
    near, _ = evaluate_root_motion(ext, 0, 0.5, loop=True)
    np.testing.assert_allclose(far - near, np.tile([0.0, 0.0, 300.0], (len(far), 1)), atol=1e-3)
    kp = keep.texture.clips[0].period
    a, _ = evaluate(keep, 0, kp - dt, loop=True)
    b, _ = evaluate(keep, 0, kp + dt, loop=True)
    # keep: the wrap interval blends 100 m back in 1/30 s; its last quarter, before the seam, is 25 m
    assert np.linalg.norm(b - a, axis=1).max() > 20.0


def test_root_loops_compose_turns():
    """A loop that walks 1 m forward turning 90° returns to its start after four loops."""
    quarter = [0.0, 1.0, np.pi / 2]
    np.testing.assert_allclose(root_loops(quarter, 4), [0.0, 0.0, 2 * np.pi], atol=1e-12)
    np.testing.assert_allclose(root_loops(quarter, 2)[:2], [1.0, 1.0], atol=1e-12)


def test_verify_adds_the_curve_back_and_stays_within_budget(tmp_path, walker):
    """verify of an extract bake measures the engine's result (in-place skin moved by the curve)
    against the rig; the figures stay within verify's 2e-3 of the diagonal, float16 included."""
    from bonevat.verify import verify

    folder = write_bake(bake(walker, BakeOptions(root_motion="extract")), tmp_path / "extract")
    report = verify(folder)
    from bonevat.tolerances import DEFAULT

    assert report.passed
    fig = report.clips[0].meshes[0]
    # the one approximation left is float16's, which the bake held within texture_drift_rel
    limit = DEFAULT.texture_drift_rel
    assert fig.frames.max_rel_error <= limit and fig.midpoints.max_rel_error <= limit, fig


MODES = ("lbs", "matrix", "dqs")
LANGUAGES = ("wgsl", "glsl", "hlsl")


@pytest.fixture(scope="module")
def extract_bakes(tmp_path_factory, walker):
    root = tmp_path_factory.mktemp("rm-bakes")
    out = {}
    for mode in MODES:
        opts = BakeOptions(mode=mode, root_motion="extract")
        out["walker", mode] = write_bake(bake(walker, opts), root / f"walker-{mode}")
        opts = BakeOptions(mode=mode, root_motion="extract", clips=("Walk", "Run"))
        out["Soldier", mode] = write_bake(bake(asset("Soldier"), opts), root / f"soldier-{mode}")
    return out


def _root_tolerance(files, clip: int, times: np.ndarray) -> np.ndarray:
    """Per component (x, z, yaw), how far the GPU's float32 bv_root_motion may be from the
    decoder's. The decoder finds the frame and fraction in float64, the GPU in float32: wrapping
    and scaling t by the rate err by a few ulps of the frame position f ≤ F_max, so the fraction
    is off by δ = 4 ε F_max; that moves the blend by δ |e_b − e_a| ≤ 2 δ max|e| and the ramp by
    δ |Δ| / N (phase = f / N), and the last multiply-adds round by 2 ulps of the result."""
    eps = float(np.finfo(np.float32).eps)
    rows = files.texture.clips[clip]
    slot = files.meta["root_motion"]["slot"]
    e = np.stack([files.texture.frame_texels(clip, f)[slot, 0, :3] for f in range(rows.frames)])
    disp = np.abs(files.meta["clips"][clip]["root_motion"]["displacement"])
    fmax = max(float(np.abs(times).max()) * rows.rate, rows.frames)
    delta = 4 * eps * fmax
    span = max(rows.rate * rows.period, 1.0)
    return delta * (2 * np.abs(e).max(axis=0) + disp / span) + 2 * eps * (np.abs(e).max(axis=0) + disp)


@pytest.mark.parametrize("interpolate", [True, False], ids=["interp", "nointerp"])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", ["walker", "Soldier"])
def test_bv_root_motion_matches_the_decoder_on_lavapipe(extract_bakes, name, mode, interpolate):
    """bv_root_motion in every language, run on lavapipe, against decode.root_motion: looping past
    the end (the open clips' wrap interval included) and clamped."""
    from test_shaders import _gpu

    from bonevat.gpu.compute import run_compute
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl
    from bonevat.shaders.compute import WORKGROUP, root_motion_kernel

    _gpu()
    files = read_bake(extract_bakes[name, mode])
    meta = files.meta
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    slot = meta["root_motion"]["slot"]
    for language in LANGUAGES:
        src = root_motion_kernel(language, meta, interpolate)
        code = {"wgsl": lambda s: s, "glsl": compile_glsl, "hlsl": lambda s: compile_hlsl(s, "main")}[
            language
        ](src)
        for ci, clip in enumerate(meta["clips"]):
            rows = files.texture.clips[ci]
            # a third of the way into each frame interval (never on a frame, where the no-blend
            # fetch switches rows), over 1.3 loops, and t = 0
            times = np.concatenate([[0.0], (np.arange(int(1.3 * rows.frames)) + 0.37) / rows.rate])
            tin = np.zeros((len(times), 4), np.float32)
            tin[:, 0] = times
            for loop in (True, False):
                (out,) = run_compute(
                    code,
                    "main",
                    storage_in=[tin],
                    storage_out=[((len(times), 4), np.float32)],
                    uniform=np.array([ci, float(loop), len(times), 0], np.float32).tobytes(),
                    texture=image,
                    workgroups=-(-len(times) // WORKGROUP),
                )
                disp = clip["root_motion"]["displacement"]
                want = np.stack(
                    [root_motion(files.texture, slot, disp, ci, float(t), loop, interpolate) for t in times]
                )
                err = np.abs(out[:, :3] - want).max(axis=0)
                tol = _root_tolerance(files, ci, times)
                assert np.all(err <= tol), (language, clip["name"], loop, err, tol)


@pytest.mark.parametrize("mode", MODES)
def test_skinning_shaders_are_unchanged_by_the_root_slot(extract_bakes, tmp_path, mode):
    """bv_skin on an extract bake (one slot more per frame) still matches the decoder on lavapipe,
    and the emitted files, bv_root_motion included, compile as engines use them (GLSL 4.50 and ES
    3.00, HLSL with the texture as a global and as a parameter, WGSL)."""
    from test_shaders import _check_on_gpu, _compile_emitted, _gpu

    from bonevat.gpu.spirv import compile_hlsl

    _gpu()
    folder = extract_bakes["walker", mode]
    _check_on_gpu(read_bake(folder), interpolate=True)
    _compile_emitted(folder, tmp_path)
    hlsl = (folder / "shaders" / "bonevat.hlsl").read_text()
    assert "bv_root_motion" in hlsl
    call = """
[numthreads(1, 1, 1)]
void main() { out_root[0] = float4(bv_root_motion(bv_bones, 0, 0.5, true), 0.0); }
"""
    head = "#define BV_TEXTURE_PARAMETER 1\nTexture2D<float4> bv_bones : register(t1);\n"
    head += "RWStructuredBuffer<float4> out_root : register(u3);\n"
    compile_hlsl(head + hlsl + call, "main")


def test_keep_bakes_emit_no_root_motion_code(tmp_path, walker):
    """A keep bake's shaders are what they were: no rootmotion section, no placeholder left."""
    folder = write_bake(bake(walker, BakeOptions(root_motion="keep")), tmp_path / "keep")
    for name in ("bonevat.wgsl", "bonevat.glsl", "bonevat.hlsl"):
        text = (folder / "shaders" / name).read_text()
        assert "bv_root_motion" not in text and "@ROOT" not in text, name


def test_a_loop_beyond_float32s_reach_is_flagged(tmp_path):
    """A root sliding 1e6 m in a loop: in place the texels fit float16, but the shaders' float32 ramp
    Δ · phase rounds by ~2 ulps of 1e6 (0.12 m), far over 1e-3 of the diagonal: the bake says so."""
    from rigs import chain_rig

    b, nodes = chain_rig(2, clip=False)
    keys = np.array([[0, 0, 0], [1e6, 0, 0]])
    b.animation("far", [(nodes[0], "translation", "LINEAR", np.array([0.0, 1.0]), keys)])
    src = tmp_path / "far.glb"
    src.write_bytes(b.glb())
    result = bake(src, BakeOptions())
    assert result.root_bone == 0 and result.precision == "half"
    assert [w.code for w in result.warnings] == ["root-motion-range"]
    assert not bake(walker_rig_path(tmp_path), BakeOptions()).warnings  # 100 m: 2 ulps = 1.5e-5 m


def walker_rig_path(tmp_path):
    path = tmp_path / "walker.glb"
    path.write_bytes(walker_rig().glb())
    return path


def test_cli_bakes_extracted_root_motion_and_eval_adds_it_back(tmp_path, walker):
    """bake --root-motion extract records it; eval --root-motion writes the moved vertices, eval
    alone the in-place ones (2.5 s into the walk: 62.5 m apart along z)."""
    from bonevat.cli import main

    out = tmp_path / "walk"
    assert main(["bake", str(walker), "-o", str(out), "--root-motion", "extract"]) == 0
    files = read_bake(out)
    assert files.meta["root_motion"]["mode"] == "extract" and files.meta["root_motion"]["slot"] == 4
    args = ["eval", str(out), "--clip", "walk", "--time", "2.5"]
    assert main([*args, "-o", str(tmp_path / "moved.npy"), "--root-motion"]) == 0
    assert main([*args, "-o", str(tmp_path / "still.npy")]) == 0
    moved, still = np.load(tmp_path / "moved.npy"), np.load(tmp_path / "still.npy")
    np.testing.assert_array_equal(moved, evaluate_root_motion(files, 0, 2.5)[0])
    np.testing.assert_allclose(moved[:, 2] - still[:, 2], 62.5, atol=0.1)
