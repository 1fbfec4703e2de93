"""Sockets: ``bonevat.decode.bone_transform`` is the rig's own bone, sampled by bonevat's scene-graph
sampler (``bonevat.anim.pose.world_matrices``, float64) from the source glTF, at the bake's frames and
between them, looping and clamped, on CesiumMan and Soldier in every bone mode; and
``bv_bone_transform`` in WGSL, GLSL and HLSL on lavapipe returns what it returns.

Tolerances (u: the unit roundoff of the texture's storage, 2⁻¹¹ for half, 2⁻²⁴ for float; ε: 2⁻²⁴,
float32 arithmetic, whose few dozen operations per matrix stay within 32 ε of the magnitudes):

- at a frame, the linear part A·L: every stored component is within u of its value (relative), a
  rotation's entries move by at most 4 |δq| ≤ 8 u for a quaternion (or dual quaternion real part)
  whose components each moved by u, the uniform scale by u: 9 u + 32 ε of the largest column norm.
  The origin: about the pivot (lbs, matrix) it is p + m + A (o − p), p exact, m = D(p) − p stored
  within u |m|, o − p (the pivot's float16 rounding) turned by A within 9 u: u |m| + 9 u |o − p|;
  about the mesh origin (dqs) R o + 2 (r_w d − d_w r + r × d): 3 · 8 u |o| (R's Frobenius norm
  moves by at most 3 × its largest entry) plus 3 u |t| from the dual part and 3 u |t| from the real
  part in the translation's formula. Both plus 32 ε of (|o| + |p| + |m| + |t|).
- between frames every mode's blend is the lerp of its texels at the frames, each within the frame
  bound above, then read as at a frame: lbs and matrix move the origin along the chord of the rig's
  origins, which lies within the rig's own chord deviation dev = |½ (G(a) + G(b)) − G(½)| of its
  midpoint; the matrix rows are that chord too; the nlerp (lbs) and the dual quaternion blend (dqs)
  normalise the chord of rotations θ apart, moving it by at most 1 − cos(θ/2) per unit column; and
  the dual quaternion blend moves the origin along a screw arc rather than the chord, whose sagitta
  is at most ½ ℓ tan(θ/4) for a chord of length ℓ. So: the frame bound + dev + those terms.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import asset

from bonevat.anim.pose import world_matrices
from bonevat.bake import BakeOptions, bake
from bonevat.decode import bone_delta, bone_transform, evaluate, unpack_influences
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake

MODES = ("lbs", "matrix", "dqs")
#: float bakes of every mode on both assets; half on CesiumMan (the same code, a coarser bound)
CASES = [(n, m, "float") for n in ("CesiumMan", "Soldier") for m in MODES] + [
    ("CesiumMan", m, "half") for m in MODES
]
EPS32 = 2.0**-24
UNIT = {"half": 2.0**-11, "float": 2.0**-24}


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    root = tmp_path_factory.mktemp("sockets")
    out = {}
    for name, mode, precision in CASES:
        clips = {"clips": ("Run", "Walk")} if name == "Soldier" else {}
        result = bake(asset(name), BakeOptions(mode=mode, precision=precision, fps=30.0, **clips))
        out[name, mode, precision] = (
            result.character,
            read_bake(write_bake(result, root / f"{name}-{mode}")),
        )
    return out


def _rig(character, clip_name, times) -> np.ndarray:
    """(T, B, 4, 4) float64 world matrices of the skeleton's nodes at clip-local ``times``."""
    sk = character.skeleton
    clip = next(c for c in character.scene.clips if c.name == clip_name)
    return world_matrices(character.scene, clip, clip.start + np.asarray(times), list(sk.nodes))[:, sk.nodes]


def _frame_bound(files, want: np.ndarray, u: float):
    """(linear, origin) bounds of the docstring for rig transforms ``want`` (..., B, 4, 4)."""
    mode = files.meta["mode"]
    bind = np.array([b["bind"] for b in files.meta["bones"]])
    o = np.linalg.norm(bind[:, :3, 3], axis=-1)
    p = np.linalg.norm(files.texture.pivots, axis=-1)
    t = np.linalg.norm(want[..., :3, 3], axis=-1)
    col = np.linalg.norm(want[..., :3, :3], axis=-2).max(axis=-1)
    arith = 32 * EPS32 * (o + p + 2 * t + col)
    lin = (9 * u + 32 * EPS32) * col
    if mode == "dqs":
        return lin, 24 * u * o + 6 * u * t + arith
    m = np.linalg.norm(want[..., :3, 3] - files.texture.pivots, axis=-1) + t  # |m| ≤ |G_t − p| + |t − D(p)|
    near = np.linalg.norm(bind[:, :3, 3] - files.texture.pivots, axis=-1)
    return lin, u * m + 9 * u * near + arith


def _errors(got, want):
    return np.abs(got[..., :3, :3] - want[..., :3, :3]).max(axis=(-1, -2)), np.linalg.norm(
        got[..., :3, 3] - want[..., :3, 3], axis=-1
    )


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle between the linear parts of a and b (..., 4, 4), scale divided out."""
    ra = a[..., :3, :3] / np.linalg.norm(a[..., :3, :3], axis=-2, keepdims=True)
    rb = b[..., :3, :3] / np.linalg.norm(b[..., :3, :3], axis=-2, keepdims=True)
    tr = np.einsum("...ji,...ji->...", ra, rb)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


@pytest.mark.parametrize("case", CASES, ids=["-".join(c) for c in CASES])
def test_bone_transform_is_the_rig_bone_at_every_frame(baked, case):
    character, files = baked[case]
    u = UNIT[case[2]]
    bones = np.arange(len(files.meta["bones"]))
    for ci, clip in enumerate(files.meta["clips"]):
        times = np.arange(clip["frames"]) / clip["rate"] if clip["rate"] else np.zeros(1)
        want = _rig(character, clip["name"], times)
        lin_bound, origin_bound = _frame_bound(files, want, u)
        for loop in (False, True):
            got = bone_transform(files, bones[None, :], ci, times[:, None], loop=loop)
            lin, origin = _errors(got, want)
            assert np.all(lin <= lin_bound), (clip["name"], loop, float((lin / lin_bound).max()))
            assert np.all(origin <= origin_bound), (clip["name"], loop, float((origin / origin_bound).max()))
            assert np.array_equal(got[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], got[..., 3, :].shape))


def _between(files, character, ci, fa, fb, t_mid, loop):
    """bone_transform at t_mid (frames fa → fb) against the rig's at t_mid, with the docstring's bound."""
    clip = files.meta["clips"][ci]
    rate = clip["rate"]
    bones = np.arange(len(files.meta["bones"]))
    ra, rb = _rig(character, clip["name"], fa / rate), _rig(character, clip["name"], fb / rate)
    rm = _rig(character, clip["name"], np.mod(t_mid, clip["loop_period"]) if loop else t_mid)
    got = bone_transform(files, bones[None, :], ci, np.asarray(t_mid)[:, None], loop=loop)
    lin_a, origin_a = _frame_bound(files, ra, UNIT[files.meta["precision"]])
    lin_b, origin_b = _frame_bound(files, rb, UNIT[files.meta["precision"]])
    dev_lin, dev_origin = _errors((ra + rb) / 2, rm)
    theta = _angle(ra, rb)
    col = np.linalg.norm(rm[..., :3, :3], axis=-2).max(axis=-1)
    lin_bound = np.maximum(lin_a, lin_b) + dev_lin + (1.0 - np.cos(theta / 2)) * col
    chord = np.linalg.norm(ra[..., :3, 3] - rb[..., :3, 3], axis=-1)
    screw = 0.5 * chord * np.tan(theta / 4) if files.meta["mode"] == "dqs" else 0.0
    origin_bound = np.maximum(origin_a, origin_b) + dev_origin + screw
    lin, origin = _errors(got, rm)
    where = (clip["name"], loop, files.meta["mode"])
    assert np.all(lin <= lin_bound), (*where, float((lin / lin_bound).max()))
    assert np.all(origin <= origin_bound), (*where, float((origin / origin_bound).max()))


@pytest.mark.parametrize("case", CASES, ids=["-".join(c) for c in CASES])
def test_bone_transform_between_frames_is_the_rig_bone_within_the_interpolation(baked, case):
    """Midpoints of every frame interval, clamped and looping, and (looping, open clips) the extra
    interval that blends the last frame into the first, one loop later."""
    character, files = baked[case]
    for ci, clip in enumerate(files.meta["clips"]):
        if clip["frames"] < 2:
            continue
        fa = np.arange(clip["frames"] - 1)
        mid = (fa + 0.5) / clip["rate"]
        _between(files, character, ci, fa, fa + 1, mid, loop=False)
        _between(files, character, ci, fa, fa + 1, mid + 2 * clip["loop_period"], loop=True)
        if not clip["closed"]:
            last = clip["frames"] - 1
            t = np.array([(last + 0.5) / clip["rate"]]) + clip["loop_period"]
            _between(files, character, ci, np.array([last]), np.array([0]), t, loop=True)


@pytest.mark.parametrize("mode", MODES)
def test_clamped_times_hold_the_ends_and_loops_repeat(baked, mode):
    character, files = baked["Soldier", mode, "float"]
    u = UNIT["float"]
    bones = np.arange(len(files.meta["bones"]))
    for ci, clip in enumerate(files.meta["clips"]):
        if clip["frames"] < 2:
            continue
        ends = np.array([0.0, clip["duration"]])
        want = _rig(character, clip["name"], ends)
        lin_bound, origin_bound = _frame_bound(files, want, u)
        got = bone_transform(
            files, bones[None, :], ci, np.array([-1.0, clip["duration"] + 1.0])[:, None], loop=False
        )
        lin, origin = _errors(got, want)
        assert np.all(lin <= lin_bound) and np.all(origin <= origin_bound), clip["name"]
        t = np.array([0.3, 0.71]) * clip["duration"]
        once = bone_transform(files, bones[None, :], ci, t[:, None], loop=True)
        later = bone_transform(files, bones[None, :], ci, (t + 3 * clip["loop_period"])[:, None], loop=True)
        lin, origin = _errors(later, once)
        # the same frames, the fraction through t + 3 · period's float64 rounding: far below the bound
        assert np.all(lin <= lin_bound[:1]) and np.all(origin <= origin_bound[:1]), clip["name"]


def test_bone_transform_moves_a_fully_weighted_vertex_as_skinning_does(baked):
    """D(t) = bone_delta applied to every vertex that one bone skins alone (first weight 1) is the
    decoder's skinned vertex, at frames and between them: the same frames, blend and reading of
    the texels. Both in float32: within 64 ε of the coordinates' magnitude plus the bone's."""
    for mode in MODES:
        _, files = baked["CesiumMan", mode, "float"]
        layout = files.meta["meshes"]["influences"]["layout"]
        prims = [p for _, ps in files.meshes for p in ps]
        bones, weights = zip(*(unpack_influences(p.color, p.uv1, p.uv2, layout) for p in prims), strict=True)
        bones, weights = np.concatenate(bones), np.concatenate(weights)
        positions = np.concatenate([p.positions for p in prims])
        alone = np.flatnonzero(weights[:, 0] == 1.0)
        assert len(alone) > 100, len(alone)
        clip = files.meta["clips"][0]
        for t in (0.0, 0.5 / clip["rate"], 0.37 * clip["duration"], 1.3 * clip["duration"]):
            skinned, _ = evaluate(files, 0, t, loop=True)
            d = bone_delta(files, bones[alone, 0], 0, t, loop=True)
            moved = np.einsum("vij,vj->vi", d[:, :3, :3], positions[alone]) + d[:, :3, 3]
            scale = np.abs(positions[alone]).max() + np.abs(d[:, :3, 3]).max()
            assert np.abs(moved - skinned[alone]).max() <= 64 * EPS32 * scale, (mode, t)


def test_bone_transform_broadcasts_and_names_bones(baked):
    _, files = baked["Soldier", "lbs", "float"]
    names = files.meta["sockets"]["bones"]
    assert names == [b["name"] for b in files.meta["bones"]]
    times = np.array([0.1, 0.25, 0.9])
    clips = np.array([0, 1, 2]) % len(files.meta["clips"])
    many = bone_transform(files, names[5], clips, times)
    one = np.stack([bone_transform(files, 5, int(c), float(t)) for c, t in zip(clips, times, strict=True)])
    assert many.shape == (3, 4, 4) and np.array_equal(many, one)
    with pytest.raises(KeyError, match="no bone named nope"):
        bone_transform(files, "nope", 0, 0.0)
    with pytest.raises(IndexError):
        bone_transform(files, len(names), 0, 0.0)


def _gpu():
    from conftest import need_tool

    from bonevat.gpu.compute import gpu_available
    from bonevat.gpu.spirv import glslang_available

    ok, why = gpu_available()
    need_tool(ok, f"a wgpu adapter (Mesa lavapipe: apt install mesa-vulkan-drivers): {why}")
    ok, why = glslang_available()
    need_tool(ok, f"glslangValidator (apt install glslang-tools): {why}")


#: bv_bone_transform against bone_transform, both float32: the same texels blended the same way, then
#: a few dozen operations in another order (and fused multiply-adds) on the GPU: a few ulps of the
#: largest value, the origin within 1e-5 of the character's diagonal as the skinned positions are
#: (tests/test_shaders.py), the linear part within 1e-5 of its largest column norm.
GPU_REL = 1e-5


def _off_frames(rows, times: np.ndarray, loop: bool) -> np.ndarray:
    """Which times (float32) sit at least a tenth of a frame from a frame boundary, or are held at
    a clip end (clamped)."""
    from bonevat.decode import frame_position

    _, _, u = frame_position(rows, times.astype(np.float64), loop)
    held = ~loop & ((times <= 0.0) | (times >= rows.duration))
    return held | ((u > 0.1) & (u < 0.9))


#: CesiumMan's float bakes in every mode, its half lbs bake (a float16 texture), and one frame fetched
#: (interpolation off) for lbs, through the library as shipped (its constant bind table); Soldier's
#: lbs bake (49 bones) through the library without the table, the kernel reading the bind matrices
#: from a storage buffer (bind_table=False): lavapipe takes minutes to compile a 49-bone constant
#: table of mat4 indexed at run time, seconds for the buffer. The rest kept to these for CI time.
GPU_CASES = [(("CesiumMan", m, "float"), True, True) for m in MODES] + [
    (("CesiumMan", "lbs", "half"), True, True),
    (("CesiumMan", "lbs", "float"), False, True),
    (("Soldier", "lbs", "float"), True, False),
]


@pytest.mark.parametrize(
    ("case", "interpolate", "table"),
    GPU_CASES,
    ids=["-".join(c) + ("" if i else "-nointerp") + ("" if b else "-bindbuffer") for c, i, b in GPU_CASES],
)
def test_bv_bone_transform_matches_bone_transform_on_lavapipe(baked, case, interpolate, table):
    """Every bone of every clip at frames, midpoints, past the end (looping and clamped) and before
    the start, in WGSL, GLSL and HLSL, through the compute harness on lavapipe (one frame fetched:
    times a tenth of a frame or more from a frame boundary, where the float32 and float64 frame
    numbers could fall either side of an integer). ``table`` False: the bind matrices come from a
    storage buffer (bonevat.shaders.compute.bind_columns) instead of the library's constant table."""
    _gpu()
    from bonevat.gpu.compute import run_compute
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl
    from bonevat.shaders.compute import WORKGROUP, bind_columns, bone_transform_kernel

    _, files = baked[case]
    meta = files.meta
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    diag = meta["accuracy"]["diagonal"]
    nb = len(meta["bones"])
    queries = []
    for loop in (True, False):
        for ci, clip in enumerate(meta["clips"]):
            rate = clip["rate"] or 1.0
            frames = np.array([0.0, 0.5, 2.5, 0.37 * clip["frames"] + 0.3, 1.3 * clip["frames"] + 0.4])
            times = np.append(frames / rate, -0.2 - 0.3 / rate).astype(np.float32)
            if not interpolate:
                times = times[_off_frames(files.texture.clips[ci], times, loop)]
            queries += [(b, ci, t, loop) for t in times for b in range(nb)]
    query = np.array(queries, np.float32)
    bones, clips, loops = (query[:, k].astype(np.int64) for k in (0, 1, 3))
    want = np.empty((len(query), 4, 4), np.float32)
    for loop in (0, 1):
        at = loops == loop
        t = query[at, 2].astype(np.float64)
        want[at] = bone_transform(files, bones[at], clips[at], t, loop=bool(loop), interpolate=interpolate)
    col = np.linalg.norm(want[:, :3, :3], axis=-2).max(axis=-1)
    codes = {
        "wgsl": bone_transform_kernel("wgsl", meta, interpolate, table),
        "glsl": compile_glsl(bone_transform_kernel("glsl", meta, interpolate, table)),
        "hlsl": compile_hlsl(bone_transform_kernel("hlsl", meta, interpolate, table), "main"),
    }
    extra = [] if table else [bind_columns(meta)]
    for language, code in codes.items():
        (out,) = run_compute(
            code,
            "main",
            storage_in=[query, *extra],
            storage_out=[((len(query) * 4, 4), np.float32)],
            uniform=np.array([len(query), 0, 0, 0], np.float32).tobytes(),
            texture=image,
            workgroups=-(-len(query) // WORKGROUP),
        )
        got = out.reshape(len(query), 4, 4).transpose(0, 2, 1)  # columns → matrix
        lin, origin = _errors(got, want)
        assert (lin / col).max() <= GPU_REL, (language, float((lin / col).max()))
        assert origin.max() / diag <= GPU_REL, (language, float(origin.max() / diag))
        assert np.array_equal(got[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (len(query), 4))), language
