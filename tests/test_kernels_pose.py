"""The compiled rigid composition (bonevat.kernels.pose) against the numpy level-by-level one.

The kernel performs the numpy path's float64 operations in the same order, without fused
multiply-adds, so the two agree bit for bit: deltas, rotations and scales, on the held-out-sized
character (bench/heldout.py), the bench library's binary tree, and seeded random branching trees
with identity and half-turn rest rotations (inverse binds σ · P exactly, with and without a
rotation P), uniform scales at rest and keyed. Rigs whose inverse binds depart from σ · P keep the
numpy path, which is checked too.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from test_rigid_trees import random_tree

from bonevat.anim.pose import pose_plan
from bonevat.anim.rigid import RigidPose, rigid_plan, rigid_pose, rigid_pose_levels
from bonevat.io.gltf_reader import read_gltf
from bonevat.rig import build_character

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_bake import LibrarySpec, library_glb
from heldout import heldout_glb


@pytest.fixture(autouse=True)
def compiled(monkeypatch):
    """rigid_pose takes the compiled composition whatever the size (bonevat.jit.use_kernels)."""
    monkeypatch.setenv("BONEVAT_KERNELS", "1")


def _equal(scene, character, times, what: str):
    sk = character.skeleton
    plan = pose_plan(scene, sk.nodes)
    rp = rigid_plan(scene, plan, sk.nodes, sk.inverse_binds)
    assert rp is not None, what
    for clip in scene.clips:
        got = rigid_pose(scene, clip, times(clip), plan, rp, sk.count)
        want = rigid_pose_levels(scene, clip, times(clip), plan, rp, sk.count)
        for name in ("comp", "q", "s", "residual"):
            a, b = getattr(got, name), getattr(want, name)
            if b is None:
                assert a is None, f"{what} {name}"
            else:
                np.testing.assert_array_equal(a, b, err_msg=f"{what}: {clip.name} {name}")
        if rp.m_ibm is None:  # the kernel's case: its parts without matrices, and those formed later
            parts = rigid_pose(scene, clip, times(clip), plan, rp, sk.count, matrices=False)
            assert not parts.matrices and parts.parts is not None
            for name, b in (("t", want.comp[:3, 3]), ("q", want.q), ("s", want.s), ("comp", want.comp)):
                a = np.broadcast_to(getattr(parts, name), b.shape)
                np.testing.assert_array_equal(a, b, err_msg=f"{what}: {clip.name} {name} from parts")
    return rp


def _grid(count):
    return lambda clip: np.linspace(clip.start - 0.05, clip.end + 0.05, count)


@pytest.mark.parametrize("which", ["heldout", "library"])
def test_built_characters_compose_bit_for_bit(tmp_path, which):
    path = tmp_path / f"{which}.glb"
    data = heldout_glb() if which == "heldout" else library_glb(LibrarySpec(63, 2, 40, 60))
    path.write_bytes(data)
    scene = read_gltf(path)
    rp = _equal(scene, build_character(scene), _grid(150), which)
    assert rp.m_ibm is None  # the kernel's case


def test_random_trees_compose_bit_for_bit(tmp_path):
    rng = np.random.default_rng(77)
    seen = set()
    for k in range(18):
        scene, character = random_tree(rng, tmp_path, k, ("none", "turns", "any")[k % 3])
        rp = _equal(scene, character, _grid(70), f"tree {k}")
        seen.add((rp.m_ibm is None, rp.q_ibm is None, rp.rest_s is None))
    # every case met: no rest rotation, half turns (P a rotation, σ P exact), any (the numpy path)
    assert {(True, True), (True, False), (False, False)} <= {c[:2] for c in seen}
    assert {True, False} <= {c[2] for c in seen}


def test_compiled_lbs_texels_equal_the_numpy_passes(tmp_path):
    """lbs texels of rigid poses (bonevat.kernels.texels against bonevat.encode.bones._lbs_rigid):
    bit for bit, on the heldout character (keys in opposite hemispheres across its noisy keys, so
    the signs flip) and random trees; read from the deltas' matrices, from the parts (t, q, s) in
    component-major arrays and from the frame-major parts a pose composed without matrices holds
    (each matrix element formed in the kernel as the pose kernel forms it); the trees with any rest
    rotation have a residual, so their texels come from the matrices."""
    from bonevat.encode.bones import _lbs_rigid, _lbs_rigid_compiled

    path = tmp_path / "heldout.glb"
    path.write_bytes(heldout_glb())
    scene = read_gltf(path)
    rigs = [(scene, build_character(scene))]
    rng = np.random.default_rng(5)
    rigs += [random_tree(rng, tmp_path, k, ("turns", "any")[k % 2]) for k in range(6)]
    residual = []
    for scene, character in rigs:
        sk = character.skeleton
        plan = pose_plan(scene, sk.nodes)
        rp = rigid_plan(scene, plan, sk.nodes, sk.inverse_binds)
        for clip in scene.clips:
            t = np.linspace(clip.start - 0.05, clip.end + 0.05, 333)
            pose = rigid_pose(scene, clip, t, plan, rp, sk.count)
            want_texels, want_fit = _lbs_rigid(pose, sk.pivots)
            # from the matrices, from the parts beside them, and from frame-major parts alone
            parts = rigid_pose(scene, clip, t, plan, rp, sk.count, matrices=False)
            poses = [pose, parts]
            if pose.residual is None:  # its parts alone say all (else its matrices are not R(q) s)
                poses.append(RigidPose(pose.q, pose.s, None, None, pose.t))
            for given in poses:
                texels, fit = _lbs_rigid_compiled(given, sk.pivots)
                np.testing.assert_array_equal(texels, want_texels)
                np.testing.assert_array_equal(fit.residual, want_fit.residual)
            assert pose.residual is not None or not parts.matrices  # the texels did not need them
            residual.append(pose.residual is not None)
    assert any(residual) and not all(residual)  # each of the matrices' kernel and the parts' ran


def test_channels_the_kernel_does_not_interpolate_compose_bit_for_bit(tmp_path):
    """Channels the compiled pose reads as evaluated by numpy (bonevat.anim.rigid.kernel_locals):
    STEP rotations and translations, CUBICSPLINE translations, single keys and keyed scales, beside
    the LINEAR channels it interpolates itself, on the same nodes' other components: bit for bit
    against the numpy level-by-level pose (the same operations in the same order)."""
    from dataclasses import replace

    rng = np.random.default_rng(11)
    for k in range(6):
        scene, character = random_tree(rng, tmp_path, k, "turns")
        for clip in scene.clips:
            changed = []
            for i, ch in enumerate(clip.channels):
                kind = (i + k) % 4
                if kind == 1:
                    ch = replace(ch, interpolation="STEP")
                elif kind == 2 and ch.path == "translation":
                    tangents = rng.normal(size=ch.values.shape)
                    ch = replace(
                        ch, interpolation="CUBICSPLINE", values=np.stack([tangents, ch.values, -tangents], 1)
                    )
                elif kind == 3:
                    ch = replace(ch, times=ch.times[:1], values=ch.values[:1])
                changed.append(ch)
            clip.channels[:] = changed
        _equal(scene, character, _grid(50), f"tree {k} with STEP, CUBICSPLINE and single keys")


def test_frames_on_the_keys_compose_bit_for_bit(tmp_path):
    """Frames exactly on key times (fraction 0 into an interval, or 1 at the last key), where the
    compiled slerp takes no sine (sin θ from the interval's arc, sin 0 = 0): bit for bit against the
    numpy pose, which takes both sines; with frames between keys in the same call, on the bench
    library's tree (keys every 0.5 s) and random trees."""
    path = tmp_path / "library.glb"
    path.write_bytes(library_glb(LibrarySpec(31, 2, 30, 60)))
    scene = read_gltf(path)
    rigs = [(scene, build_character(scene))]
    rng = np.random.default_rng(3)
    rigs += [random_tree(rng, tmp_path, k, "turns") for k in range(4)]

    def on_keys(clip):
        keys = np.unique(np.concatenate([c.times for c in clip.channels]).astype(np.float64))
        return np.sort(np.concatenate([keys, (keys[1:] + keys[:-1]) / 2]))

    for k, (scene, character) in enumerate(rigs):
        _equal(scene, character, on_keys, f"rig {k} on its keys")


def test_a_pose_sampled_without_matrices_encodes_as_its_deltas(tmp_path):
    """bonevat.sample.sample_pose (the compiled pose without its matrices) against sample_deltas:
    every encoder that reads rigid parts (lbs, matrix, dqs) writes the same texels and fit from
    either, bit for bit (the matrices formed at first use round as the pose kernel rounds them), on
    the bench library's tree and a random tree with half-turn rest rotations and keyed scales."""
    from bonevat.encode.bones import ENCODERS
    from bonevat.sample import RIGID_MIN_BONE_FRAMES, sample_deltas, sample_pose

    path = tmp_path / "library.glb"
    path.write_bytes(library_glb(LibrarySpec(31, 2, 30, 60)))
    scene = read_gltf(path)
    rigs = [(scene, build_character(scene))]
    rigs.append(random_tree(np.random.default_rng(2), tmp_path, 1, "turns"))
    for scene, character in rigs:
        pivots = character.skeleton.pivots
        frames = -(-RIGID_MIN_BONE_FRAMES // character.skeleton.count)  # posed as rigid parts from here
        for clip in scene.clips:
            t = np.linspace(clip.start, clip.end, frames)
            for mode in ("lbs", "matrix", "dqs"):
                pose = sample_pose(character, clip, t)
                assert isinstance(pose, RigidPose) and not pose.matrices
                got, got_fit = ENCODERS[mode](pose, pivots)
                want, want_fit = ENCODERS[mode](sample_deltas(character, clip, t), pivots)
                np.testing.assert_array_equal(got, want, err_msg=f"{clip.name} {mode}")
                np.testing.assert_array_equal(got_fit.residual, want_fit.residual)
                np.testing.assert_array_equal(got_fit.mirrored, want_fit.mirrored)
            np.testing.assert_array_equal(pose.deltas(), sample_deltas(character, clip, t))


def test_frame_counts_around_the_block_compose_bit_for_bit(tmp_path):
    """The compiled pose works in blocks of FRAME_BLOCK frames, each node's work a loop over the
    block's frames (vectorised, with a scalar remainder): a single frame, one frame less and more
    than a block, a block exactly and two blocks and a part, each bit for bit against the numpy pose
    (matrices and parts), on the bench library's tree (depth 6) and random trees with and without
    scales and rest rotations."""
    from bonevat.kernels.pose import FRAME_BLOCK

    path = tmp_path / "library.glb"
    path.write_bytes(library_glb(LibrarySpec(63, 2, 30, 60)))
    scene = read_gltf(path)
    rigs = [(scene, build_character(scene))]
    rng = np.random.default_rng(19)
    rigs += [random_tree(rng, tmp_path, k, ("none", "turns")[k % 2]) for k in range(4)]
    counts = (1, FRAME_BLOCK - 1, FRAME_BLOCK, FRAME_BLOCK + 1, 2 * FRAME_BLOCK + 3)
    for k, (scene, character) in enumerate(rigs):
        for count in counts:
            _equal(scene, character, _grid(count), f"rig {k}, {count} frames")


def test_frames_mirrored_within_key_intervals_compose_bit_for_bit(tmp_path):
    """A bake's frame grid (30 fps) over keys every 0.5 s puts 15 evenly spaced frames in each key
    interval, most of them mirroring another's fraction exactly (1 − u and u swapped), whose slerp
    weights the kernel reuses swapped in place of taking two sines (kernels.pose._mirrors): bit for
    bit against the numpy pose, which takes every sine; on the bench library's tree and random
    trees with half-turn rests, the grid checked to hold such frames so that the reuse is taken."""
    from bonevat.anim.rigid import kernel_locals
    from bonevat.kernels.pose import FRAME_BLOCK, _mirrors
    from bonevat.sample import frame_grid

    path = tmp_path / "library.glb"
    path.write_bytes(library_glb(LibrarySpec(31, 2, 30, 60)))
    scene = read_gltf(path)
    rigs = [(scene, build_character(scene))]
    rng = np.random.default_rng(5)
    rigs += [random_tree(rng, tmp_path, k, "turns") for k in range(3)]
    for k, (scene, character) in enumerate(rigs):
        rp = _equal(scene, character, lambda clip: frame_grid(clip, 30.0).times, f"rig {k} at 30 fps")
        if k == 0:
            clip = scene.clips[0]
            inputs = kernel_locals(clip, frame_grid(clip, 30.0).times, rp)
            mirrored = _mirrors(inputs["seg_k"], inputs["seg_u"], FRAME_BLOCK) >= 0
            assert mirrored.mean() > 0.3, "the grid should mirror most frames within their key intervals"
