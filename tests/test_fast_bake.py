"""The vectorised sampler and encoders against the straightforward ones they replace.

The reference path is the one the bake used before: every channel evaluated on its own
(``evaluate``), the hierarchy posed node by node (``world_matrices``), each delta's polar factor by
the SVD (``split_uniform_scale``) and its quaternion by ``matrix_to_quat``. The fast path must give
the same texels to float64 rounding, on a rig built to reach every branch: a node matrix that is
affine only to a tolerance, uniform and non-uniform scale (so shear below it), a mirrored bone, a
bone scaled to zero, STEP / LINEAR / CUBICSPLINE channels with shared and unshared key times, a
key interval with no arc at all, and one whose keys sit in opposite hemispheres.
"""

from __future__ import annotations

import numpy as np
import pytest
from rigs import axis_angle, strip_mesh

from bonevat.anim.curves import evaluate, evaluate_channels
from bonevat.anim.pose import pose_plan, world_matrices
from bonevat.anim.rigid import rigid_parts
from bonevat.anim.transforms import (
    compose_trs,
    continuous_sign_flips,
    continuous_signs,
    matrix_to_quat,
    quat_normalize,
    quat_to_matrix,
    rotation_to_quat,
)
from bonevat.encode.bones import ENCODERS, split_uniform_scale
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.io.gltf_reader import read_gltf
from bonevat.model import Channel, Clip
from bonevat.rig import build_character
from bonevat.sample import frame_grid, sample_deltas

ASSETS = __import__("pathlib").Path(__file__).resolve().parent / "assets"
#: Agreement asked of the two paths, relative to max(1, |value|): the deltas are products of up to
#: eight 4×4 matrices that the reference multiplies with BLAS (fused multiply-adds) and the fast
#: path elementwise in another order, a few ulps each, and the polar factor of a well-conditioned
#: matrix by Newton's iteration and by the SVD agree to a few ulps times its condition number
#: (≤ 4 here): 256 ulps of 1 covers both with room, and is 10⁹ times finer than float16's step.
TOL = 256 * float(np.finfo(np.float64).eps)
# The rigid path (bonevat.anim.rigid) composes unit quaternions down the hierarchy instead: each
# component of a product a ⊗ b is a sum of four products whose magnitudes sum to at most |a||b| = 1,
# so a level adds at most 4 ulps of 1 to the rotation's error, and R(q) at most quadruples that and
# adds 3: 16·D + 32 ulps at depth D (slerp's few ulps included), against the reference's 6·D for its
# D matrix products. Together within TOL up to depth 10, which every rig below keeps to.
RIGID_DEPTH = 10


def _close(new, ref, what):
    err = np.abs(new - ref) / np.maximum(1.0, np.abs(ref))
    assert err.max() <= TOL, f"{what}: {err.max() / np.finfo(float).eps:.0f} ulps apart"


# --------------------------------------------------------------------------------------------
# The reference: what the bake computed before


def ref_deltas(character, clip, times):
    sk = character.skeleton
    world = world_matrices(character.scene, clip, times, nodes=[int(n) for n in sk.nodes])
    return world[:, sk.nodes] @ sk.inverse_binds[None]


def ref_lbs(deltas, pivots):
    a = deltas[..., :3, :3]
    s, r, fit = split_uniform_scale(a)
    q = continuous_signs(matrix_to_quat(r), axis=0)
    moved = np.einsum("fbij,bj->fbi", a, pivots) + deltas[..., :3, 3] - pivots
    texels = np.empty((*deltas.shape[:2], 2, 4))
    texels[..., 0, :3], texels[..., 0, 3], texels[..., 1, :] = moved, s, q
    return texels, fit


def ref_matrix(deltas, pivots):
    a = deltas[..., :3, :3]
    moved = np.einsum("fbij,bj->fbi", a, pivots) + deltas[..., :3, 3] - pivots
    texels = np.concatenate([a, moved[..., None]], axis=-1)
    _, _, fit = split_uniform_scale(a)
    return texels, type(fit)(np.zeros(deltas.shape[:2]), np.zeros(deltas.shape[:2], dtype=bool))


def ref_dqs(deltas, pivots):
    a = deltas[..., :3, :3]
    _, r, fit = split_uniform_scale(a)
    real = matrix_to_quat(r)
    x, y, z, w = np.moveaxis(real, -1, 0)
    tx, ty, tz = np.moveaxis(deltas[..., :3, 3], -1, 0)
    dual = 0.5 * np.stack(
        [
            tx * w + ty * z - tz * y,
            -tx * z + ty * w + tz * x,
            tx * y - ty * x + tz * w,
            -tx * x - ty * y - tz * z,
        ],
        axis=-1,
    )
    rigid = np.abs(a - r).max(axis=(-2, -1))
    flipped = continuous_signs(real, axis=0)
    sign = np.sign(np.sum(flipped * real, axis=-1, keepdims=True))
    texels = np.stack([flipped, dual * sign], axis=-2)
    return texels, type(fit)(np.maximum(rigid, fit.residual), fit.mirrored)


REFERENCE = {"lbs": ref_lbs, "matrix": ref_matrix, "dqs": ref_dqs}


# --------------------------------------------------------------------------------------------
# A rig that reaches every branch


def _bind_strip(b, joints, world) -> None:
    """A strip mesh with one vertex per joint, bound to that joint alone, skinned to ``joints`` at
    their rest world matrices."""
    n = len(joints)
    jw = np.zeros((n, 4), int)
    jw[:, 0] = np.arange(n)
    w = np.zeros((n, 4))
    w[:, 0] = 1.0
    b.node("strip", mesh=b.mesh("strip", [strip_mesh(b, jw, w)]), skin=0)
    b.skin(joints, np.linalg.inv(np.array([world[j] for j in joints])))


@pytest.fixture(scope="module")
def awkward(tmp_path_factory):
    b = GltfBuilder()
    arm = np.eye(4)
    arm[:3, :3] = 0.5 * quat_to_matrix(axis_angle([1, 0, 0], 0.4))
    arm[3, 0] = 1e-8  # affine only to a tolerance: the pose keeps every matrix's fourth row
    root = b.node("armature", matrix=arm.T)
    world = {root: arm}

    def joint(name, parent, t, r=(0, 0, 0, 1), sc=(1, 1, 1)):
        i = b.node(name, parent, translation=t, rotation=r, scale=sc)
        world[i] = world[parent] @ compose_trs(np.array(t, float), np.array(r, float), np.array(sc, float))
        return i

    j0 = joint("j0", root, [0, 0.2, 0])
    j1 = joint("j1", j0, [0, 1, 0])
    j2 = joint("j2", j1, [0, 1, 0], sc=[1.0, 1.5, 0.7])  # shear below it
    j3 = joint("j3", j2, [0, 1, 0], r=axis_angle([0, 0, 1], 0.3))
    j4 = joint("j4", j1, [0.5, 0, 0], sc=[-1.0, 1.0, 1.0])  # mirrored
    j5 = joint("j5", j4, [0, 0.5, 0])
    joints = [j0, j1, j2, j3, j4, j5]
    _bind_strip(b, joints, world)

    t3, t4 = np.array([0.0, 0.5, 1.0]), np.array([0.0, 0.3, 0.6, 1.0])
    z, x = [0, 0, 1], [1, 0, 0]
    q_flip = np.stack([axis_angle(x, 0.2), -axis_angle(x, 1.1), axis_angle(x, 0.4), axis_angle(x, 2.9)])
    cubic = np.stack([axis_angle(z, a) for a in (0.0, 0.8, -0.5)])  # values; tangents below
    tangents = np.stack([cubic, cubic, cubic], axis=1) * np.array([0.3, 1.0, -0.2])[None, :, None]
    b.animation(
        "bend",
        [
            (j0, "rotation", "LINEAR", t3, axis_angle(z, [0.0, 0.6, 0.1])),
            (j1, "rotation", "LINEAR", t3, axis_angle(x, [0.0, -0.4, 0.9])),  # shares j0's key times
            (j0, "translation", "LINEAR", t3, [[0, 0.2, 0], [0.3, 0.1, 0], [0, 0.4, -0.2]]),
            (j1, "scale", "LINEAR", t3, [[1, 1, 1], [1.3, 1.3, 1.3], [0.8, 0.8, 0.8]]),  # uniform
            (j2, "rotation", "LINEAR", t4, q_flip),  # keys in opposite hemispheres
            (j2, "scale", "LINEAR", t3, [[1.0, 1.5, 0.7], [2.0, 0.5, 1.0], [1.0, 1.5, 0.7]]),
            (j3, "rotation", "CUBICSPLINE", t3, tangents.reshape(-1, 4)),
            (j3, "translation", "STEP", t4, [[0, 1, 0], [0.1, 1, 0], [0, 0.9, 0.1], [0, 1, 0]]),
            (j5, "rotation", "LINEAR", t3, np.repeat(axis_angle(z, 0.7)[None], 3, 0)),  # no arc at all
        ],
    )
    b.animation("vanish", [(j4, "scale", "LINEAR", np.array([0.0, 1.0]), [[-1, 1, 1], [0, 0, 0]])])
    scene = _read(tmp_path_factory, b, "awkward")
    return scene, build_character(scene)


def _read(factory, builder, name):
    path = factory.mktemp(name) / f"{name}.glb"
    path.write_bytes(builder.glb())
    return read_gltf(path)


def _times(clip):
    """The clip's 30 fps grid and times off it, before its start and after its end."""
    grid = frame_grid(clip, 30.0).times
    return np.concatenate([grid, clip.start + clip.duration * np.array([-0.5, 0.123, 0.5, 0.999, 1.7])])


# --------------------------------------------------------------------------------------------


def test_channels_evaluated_together_equal_each_evaluated_alone_bit_for_bit(awkward):
    scene, _ = awkward
    for clip in scene.clips:
        t = _times(clip)
        groups = evaluate_channels(clip.channels, t)
        assert sorted(i for members, _ in groups for i in members) == list(range(len(clip.channels)))
        for members, values in groups:
            for i, v in zip(members, values, strict=True):
                np.testing.assert_array_equal(v.T, evaluate(clip.channels[i], t))
    assert len(evaluate_channels(scene.clips[0].channels, _times(scene.clips[0]))) < len(
        scene.clips[0].channels
    )


def test_closed_form_quaternions_and_sign_flips_equal_the_reference_bit_for_bit():
    rng = np.random.default_rng(7)
    q = quat_normalize(rng.normal(size=(20000, 4)))
    m = quat_to_matrix(q)
    np.testing.assert_array_equal(rotation_to_quat(np.moveaxis(m, (1, 2), (0, 1))).T, matrix_to_quat(m))
    seq = rng.normal(size=(40, 9, 4))
    flips = continuous_sign_flips(np.moveaxis(seq, -1, 0))
    np.testing.assert_array_equal(np.where(flips[..., None], -seq, seq), continuous_signs(seq, axis=0))


def test_sample_deltas_equals_posing_node_by_node(awkward):
    scene, character = awkward
    for clip in scene.clips:
        t = _times(clip)
        _close(sample_deltas(character, clip, t), ref_deltas(character, clip, t), f"deltas of {clip.name}")
    # the rest pose and a clip of no channels on the skeleton
    empty = type(scene.clips[0])("none", [], 0.0, 1.0)
    _close(sample_deltas(character, empty, np.zeros(2)), ref_deltas(character, empty, np.zeros(2)), "rest")


@pytest.mark.parametrize("mode", sorted(ENCODERS))
def test_encoders_equal_the_svd_reference(awkward, mode):
    scene, character = awkward
    pivots = character.skeleton.pivots
    kinds = {"mirrored": False, "sheared": False, "scaled": False}
    for clip in scene.clips:
        deltas = ref_deltas(character, clip, _times(clip))
        texels, fit = ENCODERS[mode](deltas, pivots)
        want, want_fit = REFERENCE[mode](deltas, pivots)
        _close(texels, want, f"{mode} texels of {clip.name}")
        _close(fit.residual, want_fit.residual, f"{mode} fit of {clip.name}")
        np.testing.assert_array_equal(fit.mirrored, want_fit.mirrored)
        s, _, report = split_uniform_scale(deltas[..., :3, :3])
        kinds["mirrored"] |= bool(report.mirrored.any())
        kinds["sheared"] |= bool((report.residual > 1e-2).any())
        kinds["scaled"] |= bool(((np.abs(s - 1) > 0.1) & (report.residual < 1e-5)).any())  # uniform
    assert all(kinds.values()), f"the rig no longer reaches every branch: {kinds}"


@pytest.fixture
def rigid_always(monkeypatch):
    """The rigid path for poses of any size (the small rigs here are below its threshold)."""
    import bonevat.sample

    monkeypatch.setattr(bonevat.sample, "RIGID_MIN_BONE_FRAMES", 0)


@pytest.mark.parametrize("asset", ["CesiumMan.glb", "RobotExpressive.glb", "RiggedSimple.glb"])
def test_an_asset_bakes_the_same_texels(asset, rigid_always):
    scene = read_gltf(ASSETS / asset)
    character = build_character(scene)
    pivots = character.skeleton.pivots
    clip = scene.clips[0]
    times = frame_grid(clip, 30.0).times
    deltas = sample_deltas(character, clip, times)
    reference = ref_deltas(character, clip, times)
    _close(deltas, reference, f"{asset} deltas")
    for mode, encode in ENCODERS.items():
        _close(encode(deltas, pivots)[0], REFERENCE[mode](reference, pivots)[0], f"{asset} {mode} texels")


def test_compose_trs_is_what_the_pose_composes():
    # the rest pose of a node composed from its TRS is its matrix exactly (no rounding between)
    rng = np.random.default_rng(3)
    t, r, s = rng.normal(size=(50, 3)), quat_normalize(rng.normal(size=(50, 4))), rng.uniform(0.5, 2, (50, 3))
    from bonevat.anim.pose import compose_components

    got = compose_components(t.T, r.T, s.T)
    np.testing.assert_array_equal(np.moveaxis(got, (0, 1), (1, 2)), compose_trs(t, r, s)[:, :3])


@pytest.mark.parametrize("rows", [(3, 3), (3, 4), (4, 3), (4, 4)])
def test_affine_product_is_the_matrix_product(rows):
    from bonevat.anim.pose import affine_product, to_components

    rng = np.random.default_rng(sum(rows))
    p, q = rng.normal(size=(2, 5, 7, 4, 4))
    p[..., 3, :], q[..., 3, :] = (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0)
    if rows[0] == 4:
        p[..., 3, :] += rng.normal(scale=1e-7, size=(5, 7, 4))
    if rows[1] == 4:
        q[..., 3, :] += rng.normal(scale=1e-7, size=(5, 7, 4))
    cp, cq = to_components(p), to_components(q)
    assert (len(cp), len(cq)) == rows
    got = affine_product(cp, cq)
    want = p @ q
    full = np.zeros((5, 7, 4, 4))
    full[..., : len(got), :] = np.moveaxis(got, (0, 1), (2, 3))
    if len(got) == 3:
        full[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
    _close(full, want, f"{rows} product")


# --------------------------------------------------------------------------------------------
# Rigs without shear: posed as quaternions, translations and scales (bonevat.anim.rigid)


def _rigid_rig(factory, rest_rotation: bool):
    """Uniform scales only, every branch of the rigid path: an unanimated, scaled, rotated armature
    above the joints (a level that does not move); a level of one child per parent, one of two
    children each, one that must gather (a parent with one child beside a parent with none);
    joints listed out of hierarchy order; uniform scale animated; LINEAR (with an interval of no
    arc and keys in opposite hemispheres), STEP and CUBICSPLINE rotations, a single-key channel,
    STEP translation. With ``rest_rotation`` the bind pose is rotated, so the float32 inverse binds
    are σ·P only to float32's rounding (the path that measures their departure); without, they
    are a scale and a translation exactly."""
    b = GltfBuilder()

    def rot(axis, angle):
        return axis_angle(axis, angle) if rest_rotation else np.array([0.0, 0.0, 0.0, 1.0])

    x, y, z = [1, 0, 0], [0, 1, 0], [0, 0, 1]
    root = b.node("armature", translation=[0.1, 0, 0], rotation=rot(x, 0.4), scale=[2.0, 2.0, 2.0])
    world = {root: compose_trs(np.array([0.1, 0, 0]), rot(x, 0.4), np.full(3, 2.0))}

    def joint(name, parent, t, r=None, sc=1.0):
        r = np.array([0, 0, 0, 1.0]) if r is None else r
        i = b.node(name, parent, translation=t, rotation=r, scale=[sc, sc, sc])
        world[i] = world[parent] @ compose_trs(np.array(t, float), np.array(r, float), np.full(3, sc))
        return i

    j0 = joint("hips", root, [0, 1, 0], rot(z, 0.2))
    j1 = joint("spine", j0, [0, 0.5, 0], rot(y, 0.3), 1.5)
    j2 = joint("arm_l", j1, [0.4, 0.2, 0], rot(z, -0.5))
    j3 = joint("arm_r", j1, [-0.4, 0.2, 0], rot(z, 0.5))
    j4 = joint("hand_l", j2, [0.5, 0, 0])
    j5 = joint("hand_r", j3, [-0.5, 0, 0], rot(x, 0.1), 0.8)
    j6 = joint("finger", j4, [0.1, 0, 0])  # hand_r has no child: this level gathers
    joints = [j3, j0, j5, j1, j6, j2, j4]  # not the hierarchy's order
    _bind_strip(b, joints, world)

    t3, t4 = np.array([0.0, 0.5, 1.0]), np.array([0.0, 0.3, 0.6, 1.0])
    q_flip = np.stack([axis_angle(x, 0.2), -axis_angle(x, 1.1), axis_angle(x, 0.4), axis_angle(x, 2.9)])
    cubic = np.stack([axis_angle(z, a) for a in (0.0, 0.8, -0.5)])
    tangents = np.stack([cubic, cubic, cubic], axis=1) * np.array([0.3, 1.0, -0.2])[None, :, None]
    b.animation(
        "wave",
        [
            (j0, "translation", "LINEAR", t3, [[0, 1, 0], [0.3, 1.1, 0], [0, 0.9, -0.2]]),
            (j0, "rotation", "LINEAR", t3, axis_angle(z, [0.2, 0.6, 0.1])),
            (j1, "scale", "LINEAR", t3, [[1.5] * 3, [1.9] * 3, [1.2] * 3]),
            (j1, "rotation", "LINEAR", t4, q_flip),
            (j2, "rotation", "STEP", t4, np.stack([axis_angle(z, a) for a in (-0.5, 0.1, 0.7, -0.2)])),
            (j3, "rotation", "CUBICSPLINE", t3, tangents.reshape(-1, 4)),
            (j4, "rotation", "LINEAR", t3, np.repeat(axis_angle(y, 0.7)[None], 3, 0)),  # no arc
            (j5, "translation", "STEP", t4, [[-0.5, 0, 0], [-0.6, 0, 0], [-0.5, 0.1, 0], [-0.5, 0, 0]]),
            (j6, "rotation", "LINEAR", np.array([0.4]), axis_angle(x, [0.9])),  # a single key
        ],
    )
    b.animation("rest", [(j5, "scale", "LINEAR", t3, [[0.8] * 3, [0.8] * 3, [0.8] * 3])])
    b.animation("stretch", [(j2, "scale", "LINEAR", t3, [[1, 1, 1], [1, 1.4, 1], [1, 1, 1]])])  # not uniform
    scene = _read(factory, b, f"rigid-{rest_rotation}")
    return scene, build_character(scene)


@pytest.mark.parametrize("rest_rotation", [False, True])
def test_a_rig_without_shear_is_posed_rigidly_and_bakes_the_same_texels(
    tmp_path_factory, rest_rotation, rigid_always
):
    scene, character = _rigid_rig(tmp_path_factory, rest_rotation)
    pivots = character.skeleton.pivots
    depth = len(pose_plan(scene, character.skeleton.nodes).levels) - 1
    assert depth <= RIGID_DEPTH
    # a rotation key of no length (which glTF files may not hold, other sources might): the
    # matrix path poses it as no rotation, which no quaternion product does
    spine = int(character.skeleton.nodes[3])
    zero = np.array([[0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 1]], float)
    void = Clip("void", [Channel(spine, "rotation", "LINEAR", np.array([0.0, 0.5, 1.0]), zero)], 0.0, 1.0)
    for clip in [*scene.clips, void]:
        t = _times(clip)
        deltas = sample_deltas(character, clip, t)
        rigid = rigid_parts(deltas) is not None
        expected = clip.name not in ("stretch", "void")
        assert rigid == expected, f"{clip.name}: the rigid path {'not ' * rigid}taken"
        reference = ref_deltas(character, clip, t)
        _close(deltas, reference, f"deltas of {clip.name}")
        for mode, encode in ENCODERS.items():
            texels, fit = encode(deltas, pivots)
            want, want_fit = REFERENCE[mode](reference, pivots)
            _close(texels, want, f"{mode} texels of {clip.name}")
            _close(fit.residual, want_fit.residual, f"{mode} fit of {clip.name}")
            np.testing.assert_array_equal(fit.mirrored, want_fit.mirrored)
    # the float32 inverse binds of a rotated bind pose depart from σ·P by float32's rounding, which
    # the fit reports (and which stays below any tolerance of the bake)
    wave = scene.clips[0]
    _, fit = ENCODERS["lbs"](sample_deltas(character, wave, _times(wave)), pivots)
    assert (fit.residual.max() > 1e-12) == rest_rotation


def test_sampled_rigid_deltas_are_read_only_and_their_parts_go_with_them_alone(
    awkward, tmp_path_factory, rigid_always
):
    scene, character = _rigid_rig(tmp_path_factory, True)
    clip = scene.clips[0]
    deltas = sample_deltas(character, clip, _times(clip))
    with pytest.raises(ValueError):
        deltas[0, 0, 0, 0] = 1.0
    assert rigid_parts(deltas.copy()) is None and rigid_parts(deltas[1:]) is None
    # the awkward rig (non-uniform scale, a mirrored bone, an affine-to-a-tolerance armature) never
    # takes the rigid path
    scene, character = awkward
    assert all(rigid_parts(sample_deltas(character, c, _times(c))) is None for c in scene.clips)


def test_a_level_stored_with_its_last_row_poses_some_of_its_nodes(tmp_path_factory):
    """A level of the hierarchy holding a matrix affine only to a tolerance keeps every last row;
    its animated nodes' last rows are set to (0, 0, 0, 1) whether one or four of its
    five nodes are animated (Blender's USD rest transforms carry such float32 noise)."""
    b = GltfBuilder()
    root = b.node("root", translation=[0, 0, 0])
    world = {root: np.eye(4)}
    kids = []
    for k in range(5):
        m = compose_trs(np.array([k - 2.0, 1.0, 0.0]), axis_angle([0, 0, 1], 0.1 * k), np.ones(3))
        if k == 2:
            m[3, 1] = 1e-8  # affine only to a tolerance
        kids.append(b.node(f"kid{k}", root, matrix=m.T))
        world[kids[-1]] = m
    _bind_strip(b, kids, world)
    t = np.array([0.0, 1.0])
    spin = axis_angle([1, 0, 0], [0.0, 0.8])
    for count in (1, 4):
        b.animation(f"some{count}", [(kids[k], "rotation", "LINEAR", t, spin) for k in range(count)])
    scene = _read(tmp_path_factory, b, "lastrow")
    character = build_character(scene)
    for clip in scene.clips:
        times = np.linspace(0.0, 1.0, 5)
        _close(sample_deltas(character, clip, times), ref_deltas(character, clip, times), clip.name)


def test_channel_groups_are_the_channels_sharing_interpolation_path_shape_and_key_times():
    """bonevat.anim.curves.channel_groups (channels gathered by their times array's identity first,
    then by shape, then merged where times bytes are equal) against the definition: one group per
    (interpolation, path, values' shape past the keys, key times' bytes), members in channel order,
    groups in the order of their first channel, values stacked. Seeded channels sharing times
    arrays, holding equal times in distinct arrays, and mixing LINEAR and CUBICSPLINE shapes."""
    from bonevat.anim.curves import channel_groups
    from bonevat.model import Channel

    rng = np.random.default_rng(4)
    for _ in range(40):
        shared = [np.arange(k, dtype=np.float64) for k in (2, 3, 3)]
        channels = []
        for node in range(int(rng.integers(1, 12))):
            times = shared[int(rng.integers(0, 3))]
            if rng.random() < 0.3:
                times = times.copy()  # equal times, another array
            interp = ["LINEAR", "STEP", "CUBICSPLINE"][int(rng.integers(0, 3))]
            path = ["rotation", "translation"][int(rng.integers(0, 2))]
            width = 4 if path == "rotation" else 3
            shape = (len(times), 3, width) if interp == "CUBICSPLINE" else (len(times), width)
            channels.append(Channel(node, path, interp, times, rng.normal(size=shape)))
        want: dict[tuple, list[int]] = {}
        for i, ch in enumerate(channels):
            key = (ch.interpolation, ch.path, ch.values.shape[1:], ch.times.tobytes())
            want.setdefault(key, []).append(i)
        got = channel_groups(channels)
        assert [m for m, _ in got] == list(want.values())
        for members, values in got:
            np.testing.assert_array_equal(values, np.stack([channels[i].values for i in members]))
