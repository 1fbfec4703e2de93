"""The default bake's shortcuts change no byte of what it writes.

* :mod:`bonevat.stages.rootplan` knows before sampling that ``--root-motion auto`` extracts (no
  sections searched, no second sampling): it says so only where the bake's own decision, made
  after sampling with the rounded weights, agrees;
* the rate search settles a multiple over budget on its worst vertices
  (:func:`bonevat.stages.grids.proven_over`), first at the key intervals where they are worst
  (:func:`bonevat.stages.grids.witness_over`), measures a sectioned grid's blocks on the vertices
  their bounds leave (:data:`bonevat.stages.grids.BOUNDED_BLOCKS`), and forms one grid's midpoint
  differences once (:data:`bonevat.stages.grids.DIFFS_KEPT`); a bake with none of these is the same;
  a block's vertices are measured in the blocks their bounds may decide alone
  (:data:`bonevat.stages.grids.BLOCKS_APART`) and a grid's larger share of vertices does not measure
  the smaller share's again (:data:`bonevat.stages.grids.REMEASURE_SHARES`): the same shares and
  the same per-vertex figures; a witness's runs of intervals are asked of the store in one call
  (:data:`bonevat.stages.grids.JOINED_RUNS`);
* on the compiled path the linear modes' midpoint differences are formed by a kernel
  (:data:`bonevat.stages.grids.COMPILED_DIFFS`); the same bake with numpy forming them;
* an lbs bake's rate search samples its midpoint poses without their matrices
  (:data:`bonevat.stages.grids.POSES_WITHOUT_MATRICES`); the same bake sampling the deltas;
* the rate search forms each frame interval's midpoint difference once per clip, where its grids
  share the interval's three times (:mod:`bonevat.stages.intervals`); forming every grid whole is
  the same bake, in every mode and on either path;
* :func:`bonevat.keyrate.key_grid` finds each clip's key grid once per bake
  (:func:`bonevat.keyrate.remembered_key_grids`);
* :func:`bonevat.io.gltf_channels.bulk_channels` reads and checks every animation channel at once
  (the per-channel reader in :mod:`bonevat.io.gltf_reader` the same bake);
* ``--precision auto`` on the compiled path measures float32 only where float16 is over (each
  precision's figures are the same measured apart as in one pass there).

Equalities here are exact (array_equal): each shortcut either computes the same float64 values
by the same operations or decides what the full measure decides, so no tolerance applies.
"""

from __future__ import annotations

import contextlib
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from rigs import axis_angle, chain_rig, strip_mesh, turning_rig_glb

from bonevat.accuracy import diagonals, mesh_offsets
from bonevat.bake import BakeOptions, bake
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.rootmotion import TRAVEL_REL
from bonevat.sample import frame_grid, rest_deltas, sectioned_grid
from bonevat.stages import grids as grid_stage
from bonevat.stages import intervals
from bonevat.stages.grids import _midpoint_error, proven_over, suspect_vertices
from bonevat.stages.inputs import read_inputs
from bonevat.stages.poses import extract_root_motion, root_motion_bone, sample
from bonevat.stages.precision import measure_candidates
from bonevat.stages.rootplan import extracts_for_certain
from bonevat.stages.sections import block_starts
from bonevat.stages.skins import encode_skins, rig_influences
from bonevat.stages.texels import encode_texels

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_bake import LibrarySpec, library_glb


def _walker(tmp_path, travel: float, name: str = "walk.glb"):
    """chain_rig's 3-joint chain whose root moves ``travel`` along +x over one second while j1
    bends: the chain's rest diagonal is about 2."""
    b, nodes = chain_rig(3, clip=False)
    t = np.linspace(0.0, 1.0, 25)
    b.animation(
        "walk",
        [
            (nodes[0], "translation", "LINEAR", t, np.stack([travel * t, 0 * t, 0 * t], 1)),
            (nodes[1], "rotation", "LINEAR", t, axis_angle([0, 0, 1], 1.5 * np.sin(6 * t))),
        ],
    )
    path = tmp_path / name
    path.write_bytes(b.glb())
    return path


def _decision_after_sampling(path, options):
    inputs = read_inputs([path], options)
    grids = grid_stage.measured_grids(
        options, inputs.character, inputs.clips, rig_influences(inputs.character)
    )
    sampled = sample(inputs.character, inputs.clips, grids)
    skins = encode_skins(inputs.character, inputs.influences, 8, np.concatenate(sampled))
    return root_motion_bone(options, inputs.character.skeleton, sampled, skins.scene_diagonal)


@pytest.mark.parametrize("travel", [0.0, 0.5, 3.0])
def test_root_extraction_known_before_sampling_agrees_with_the_bake(tmp_path, travel):
    path = _walker(tmp_path, travel)
    inputs = read_inputs([path], BakeOptions())
    probe = rig_influences(inputs.character)
    certain = extracts_for_certain(BakeOptions(), inputs.character, inputs.clips, probe)
    after = _decision_after_sampling(path, BakeOptions())
    assert certain == (travel > 0.0)  # 0.5 and 3 are far over 1% of a diagonal of about 2
    if certain:
        assert after is not None
    assert extracts_for_certain(BakeOptions(root_motion="extract"), inputs.character, inputs.clips, probe)
    assert not extracts_for_certain(BakeOptions(root_motion="keep"), inputs.character, inputs.clips, probe)


def test_a_travel_at_the_threshold_is_left_to_the_bake(tmp_path):
    """Ending within the rounding bound of 1% of the diagonal: not certain, and the bake decides as it
    always did (after sampling)."""
    path = _walker(tmp_path, 1.0)
    inputs = read_inputs([path], BakeOptions())
    probe = rig_influences(inputs.character)
    rest = rest_deltas(inputs.character)
    diag = float(diagonals(probe, rest, 1)[0])
    path = _walker(tmp_path, TRAVEL_REL * diag, "edge.glb")
    inputs = read_inputs([path], BakeOptions())
    assert not extracts_for_certain(BakeOptions(), inputs.character, inputs.clips, probe)


def _fan(tmp_path, omega: float):
    """A two-joint rig whose 400 vertices lie along j0 and j1 (some blended): j0 turns at ω (1 + 2t)
    rad/s with keys at 24/s, so j1's pivot leaves the chord between frames and the lowest multiples
    are over budget."""
    b = GltfBuilder()
    j0 = b.node("j0", None)
    j1 = b.node("j1", j0, translation=[0, 1.0, 0])
    n = 400
    s = np.linspace(0.0, 2.0, n)
    pos = np.stack([0.05 * np.sin(7 * s), s, 0.05 * np.cos(5 * s)], 1)
    joints = np.zeros((n, 4), int)
    joints[:, 1] = 1
    w1 = np.clip(s - 0.5, 0.0, 1.0)
    weights = np.zeros((n, 4))
    weights[:, 0], weights[:, 1] = 1.0 - w1, w1
    strong = w1 > 0.5  # strongest first
    joints[strong] = [1, 0, 0, 0]
    weights[strong, 0], weights[strong, 1] = w1[strong], 1.0 - w1[strong]
    mesh = b.mesh("fan", [strip_mesh(b, joints, weights, pos)])
    b.node("fan", mesh=mesh, skin=0)
    bind = np.repeat(np.eye(4)[None], 2, 0)
    bind[1, 1, 3] = 1.0
    b.skin([j0, j1], np.linalg.inv(bind))
    t = np.arange(25) / 24
    b.animation("turn", [(j0, "rotation", "LINEAR", t, axis_angle([0, 0, 1], omega * t * (1 + t)))])
    path = tmp_path / "fan.glb"
    path.write_bytes(b.glb())
    return path


def _fan_search(tmp_path):
    """The fan's character and clip as the rate search sees them: (character, clip, its influences,
    (diagonals, offsets), the interpolation limits (max, p99))."""
    options = BakeOptions()
    inputs = read_inputs([_fan(tmp_path, 6.0)], options)
    ch, (clip,) = inputs.character, inputs.clips
    probe = rig_influences(ch)
    sizes = (diagonals(probe, rest_deltas(ch), 1), mesh_offsets(probe, 1))
    tol = options.tolerances
    return ch, clip, probe, sizes, (tol.interpolation_rel, tol.interpolation_p99_rel)


def test_a_proof_by_suspects_agrees_with_every_vertex(tmp_path):
    """At every multiple, proven_over says over only where the measure of every vertex is over, and
    it settles the multiples far over budget."""
    ch, clip, probe, sizes, limits = _fan_search(tmp_path)
    _, rel = _midpoint_error("lbs", ch, clip, 24.0, probe, sizes, ["fan"])
    suspects = suspect_vertices(rel, sizes[1])
    assert len(suspects) == 64  # MIN_SUSPECTS of 400 vertices
    proofs = []
    for m in range(1, 13):
        full, _ = _midpoint_error("lbs", ch, clip, 24.0 * m, probe, sizes, ["fan"])
        over = max(full[0]["max"] / limits[0], full[0]["p99"] / limits[1]) > 1.0
        proof = proven_over("lbs", ch, clip, 24.0 * m, probe, sizes, limits, suspects)
        assert over or not proof
        proofs.append((over, proof))
    assert (True, True) in proofs and (False, False) in proofs
    assert frame_grid(clip, 24.0).count == 25


def _same_bake(a, b):
    assert np.array_equal(a.image, b.image) and a.precision == b.precision
    assert [(c.name, c.frames, c.grid.reason, c.grid.midpoint) for c in a.clips] == [
        (c.name, c.frames, c.grid.reason, c.grid.midpoint) for c in b.clips
    ]
    for ma, mb in zip(a.meshes, b.meshes, strict=True):
        for pa, pb in zip(ma.primitives, mb.primitives, strict=True):
            assert pa.attributes.keys() == pb.attributes.keys()
            assert all(np.array_equal(pa.attributes[k], pb.attributes[k]) for k in pa.attributes)


@pytest.mark.parametrize("mode", ["lbs", "vertex"])
@pytest.mark.parametrize("which", ["fan", "burst", "walk"])
def test_the_shortcuts_bake_the_same_as_the_full_measures(tmp_path, monkeypatch, which, mode):
    """In every mode: a vertex bake's rate search measures every vertex at once (it collects no
    suspects), and a shortcut that assumed a subset there changed its grids."""
    if which == "fan":
        path = _fan(tmp_path, 6.0)
    elif which == "walk":
        path = _walker(tmp_path, 3.0)
    else:
        path = _burst(tmp_path)
    options = BakeOptions(mode=mode)
    fast = bake(path, options)
    monkeypatch.setattr(grid_stage, "DIFFS_KEPT", 0)
    monkeypatch.setattr(grid_stage, "proven_over", lambda *a: False)
    monkeypatch.setattr(grid_stage, "WITNESS_KEYS", 0)
    monkeypatch.setattr(grid_stage, "BOUNDED_BLOCKS", False)
    monkeypatch.setattr(intervals, "SHARED", False)
    monkeypatch.setattr("bonevat.bake.extracts_for_certain", lambda *a: False)
    monkeypatch.setattr("bonevat.bake.remembered_key_grids", contextlib.nullcontext)
    monkeypatch.setattr("bonevat.io.gltf_reader.bulk_channels", lambda *a: None)
    _same_bake(fast, bake(path, options))


def _burst(tmp_path):
    """A sectioned clip: a multiple and its blocks, a sectioned grid and its blocks."""
    t = np.arange(49) / 24
    speed = np.full(48, 0.3)
    speed[20:24] = 8.0
    angles = np.concatenate([[0.0], np.cumsum(speed / 24)])
    path = tmp_path / "burst.glb"
    path.write_bytes(turning_rig_glb({"burst": (t, angles)}))
    return path


@pytest.mark.parametrize("which, mode", [("fan", "lbs"), ("burst", "lbs"), ("burst", "matrix")])
def test_compiled_midpoint_differences_bake_the_same(tmp_path, monkeypatch, which, mode):
    """The kernels forced on (these rigs are below bonevat.jit.MIN_WORK)."""
    monkeypatch.setenv("BONEVAT_KERNELS", "1")
    path = _fan(tmp_path, 6.0) if which == "fan" else _burst(tmp_path)
    options = BakeOptions(mode=mode)
    fast = bake(path, options)
    monkeypatch.setattr(grid_stage, "COMPILED_DIFFS", False)
    _same_bake(fast, bake(path, options))


@pytest.mark.parametrize("which", ["fan", "burst", "walk"])
def test_midpoint_poses_without_matrices_bake_the_same(tmp_path, monkeypatch, which):
    """The kernels forced on (the compiled pose is the one that leaves matrices out), and rigid
    poses taken at any size (these rigs are below bonevat.sample.RIGID_MIN_BONE_FRAMES); the rate
    search is checked to have sampled poses without them."""
    from bonevat.anim.rigid import RigidPose
    from bonevat.sample import sample_pose

    monkeypatch.setenv("BONEVAT_KERNELS", "1")
    monkeypatch.setattr("bonevat.sample.RIGID_MIN_BONE_FRAMES", 0)
    path = {"fan": lambda: _fan(tmp_path, 6.0), "burst": lambda: _burst(tmp_path)}.get(
        which, lambda: _walker(tmp_path, 3.0)
    )()
    without = []

    def counted(*args):
        pose = sample_pose(*args)
        without.append(isinstance(pose, RigidPose) and not pose.matrices)
        return pose

    monkeypatch.setattr(grid_stage, "sample_pose", counted)
    fast = bake(path, BakeOptions(mode="lbs"))
    assert any(without)
    monkeypatch.setattr(grid_stage, "POSES_WITHOUT_MATRICES", False)
    _same_bake(fast, bake(path, BakeOptions(mode="lbs")))


@pytest.mark.parametrize(
    "mode, kernels, predicted",
    [("lbs", "0", True), ("lbs", "1", True), ("matrix", "1", True), ("dqs", "0", True), ("lbs", "1", False)],
)
def test_the_search_shortcuts_on_a_library_bake_the_same(tmp_path, monkeypatch, mode, kernels, predicted):
    """bench_bake.py's library in small (63 bones, enough for the rigid poser at the search's grids;
    2 clips of 8 key intervals), the bounds used from its 200 vertices (8 suspects at least): most of
    the intervals the search asks for are found formed, and the bake is the one that forms every
    grid whole, refutes on every interval and measures every vertex of every block, with the kernels
    on and off (each mode's encoder once). With sections predicted from the key grid (the default),
    a clip at least is in sections; without (``predicted`` False: the even multiple searched first,
    sections chosen from it), one clip is in sections, multiples are refuted at two key intervals
    and blocks are measured on the vertices their bounds leave (compiled path)."""
    monkeypatch.setenv("BONEVAT_KERNELS", kernels)
    monkeypatch.setattr(grid_stage, "PREDICTED_SECTIONS", predicted)
    monkeypatch.setattr(grid_stage, "BOUNDED_MIN_VERTICES", 0)
    monkeypatch.setattr(grid_stage, "MIN_SUSPECTS", 8)
    path = tmp_path / "library.glb"
    path.write_bytes(library_glb(LibrarySpec(63, 2, 120, 200)))
    formed, asked, refuted, settled = [], [], [], []
    real_add, real_diffs = intervals.IntervalStore._add, intervals.IntervalStore.diffs
    real_witness, real_blocks = grid_stage.witness_over, grid_stage._blocks_by_bounds

    def add(self, keys, *args):
        formed.append(len(keys))
        return real_add(self, keys, *args)

    def diffs(self, times, *args):
        asked.append((len(times) - 1) // 2)
        return real_diffs(self, times, *args)

    def witness(*args):
        refuted.append(real_witness(*args))
        return refuted[-1]

    def blocks(*args):
        settled.append(real_blocks(*args) is not None)
        return real_blocks(*args)

    monkeypatch.setattr(intervals.IntervalStore, "_add", add)
    monkeypatch.setattr(intervals.IntervalStore, "diffs", diffs)
    monkeypatch.setattr(grid_stage, "witness_over", witness)
    monkeypatch.setattr(grid_stage, "_blocks_by_bounds", blocks)
    options = BakeOptions(mode=mode)
    fast = bake(path, options)
    in_sections = sum(c.grid.how == "sections" for c in fast.clips)
    assert sum(formed) < 0.8 * sum(asked)
    if predicted:
        assert in_sections >= 1
    else:
        assert in_sections == 1 and any(refuted) and any(settled) == (kernels == "1")
    monkeypatch.setattr(grid_stage, "JOINED_RUNS", False)  # a witness's runs asked one by one
    monkeypatch.setattr(grid_stage, "BLOCKS_APART", False)
    monkeypatch.setattr(grid_stage, "REMEASURE_SHARES", True)
    _same_bake(fast, bake(path, options))
    monkeypatch.setattr(intervals, "SHARED", False)
    monkeypatch.setattr(grid_stage, "WITNESS_KEYS", 0)
    monkeypatch.setattr(grid_stage, "BOUNDED_BLOCKS", False)
    _same_bake(fast, bake(path, options))


def test_a_store_past_its_memory_bakes_the_same(tmp_path, monkeypatch):
    """A clip whose differences pass STORE_BYTES (here a few intervals' worth) forms its next grids
    whole: the same bake."""
    monkeypatch.setattr(intervals, "STORE_BYTES", 1 << 16)
    path = tmp_path / "library.glb"
    path.write_bytes(library_glb(LibrarySpec(63, 2, 120, 200)))
    full = []
    real = intervals.IntervalStore.diffs

    def diffs(self, *args):
        out = real(self, *args)
        full.append(self.shared)
        return out

    monkeypatch.setattr(intervals.IntervalStore, "diffs", diffs)
    fast = bake(path, BakeOptions())
    assert not all(full)
    monkeypatch.setattr(intervals, "SHARED", False)
    _same_bake(fast, bake(path, BakeOptions()))


def test_a_witness_agrees_with_every_vertex(tmp_path):
    """At every multiple, witness_over (two key intervals of the fan's 24) says over only where the
    measure of every vertex is over, and it settles the multiples far over budget."""
    ch, clip, probe, sizes, limits = _fan_search(tmp_path)
    _, rel = _midpoint_error("lbs", ch, clip, 24.0, probe, sizes, ["fan"])
    suspects = suspect_vertices(rel, sizes[1])
    proofs = []
    for m in range(1, 13):
        full, _ = _midpoint_error("lbs", ch, clip, 24.0 * m, probe, sizes, ["fan"])
        over = max(full[0]["max"] / limits[0], full[0]["p99"] / limits[1]) > 1.0
        for measured in (1, max(1, m - 1)):
            multiples = (Fraction(24), measured, m)
            proof = grid_stage.witness_over("lbs", ch, clip, multiples, probe, sizes, limits, suspects)
            assert over or not proof
            proofs.append((over, proof))
    assert (True, True) in proofs and (False, False) in proofs


@pytest.mark.parametrize("runs", [[(0, 2)], [(0, 5)], [(0, 2), (8, 6), (16, 3)]])
def test_bounded_block_shares_are_every_vertex_s(tmp_path, monkeypatch, runs):
    """On the compiled path, the fan's block shares measured on the vertices whose bounds may decide
    each block are every vertex's, bit for bit, and the bounds leave some vertices unmeasured."""
    monkeypatch.setenv("BONEVAT_KERNELS", "1")
    monkeypatch.setattr(grid_stage, "BOUNDED_MIN_VERTICES", 0)
    monkeypatch.setattr(grid_stage, "MIN_SUSPECTS", 8)
    ch, clip, probe, sizes, limits = _fan_search(tmp_path)
    grid = sectioned_grid(clip, Fraction(24), 24, runs)
    starts = block_starts(24)
    bounded = grid_stage._blocks_by_bounds(
        "lbs",
        ch,
        clip,
        grid_stage.midpoint_times(grid),
        probe,
        grid.frame_at_key(starts),
        grid.held,
        sizes[1],
    )
    assert bounded is not None
    full = grid_stage._worst_per_vertex(
        "lbs", ch, clip, grid_stage.midpoint_times(grid), probe, grid.frame_at_key(starts), grid.held
    )
    assert np.all(bounded >= full) and np.any(bounded > full)  # an upper bound where not measured
    shares = grid_stage.block_shares("lbs", ch, clip, grid, starts, probe, sizes, limits)
    monkeypatch.setattr(grid_stage, "BLOCKS_APART", False)  # a vertex measured in every block
    assert np.array_equal(
        shares, grid_stage.block_shares("lbs", ch, clip, grid, starts, probe, sizes, limits)
    )
    monkeypatch.setattr(grid_stage, "BOUNDED_BLOCKS", False)
    assert np.array_equal(
        shares, grid_stage.block_shares("lbs", ch, clip, grid, starts, probe, sizes, limits)
    )


def test_each_precision_measured_apart_is_the_one_pass_figure(tmp_path, monkeypatch):
    """On the compiled path, which the bake takes where it measures precisions apart."""
    monkeypatch.setenv("BONEVAT_KERNELS", "1")
    path = _fan(tmp_path, 2.0)
    options = BakeOptions(fps=48.0)
    inputs = read_inputs([path], options)
    grids = grid_stage.forced_grids(inputs.clips, 48.0)
    sampled = sample(inputs.character, inputs.clips, grids)
    skins = encode_skins(inputs.character, inputs.influences, 8, np.concatenate(sampled))
    poses = extract_root_motion(options, inputs.character, sampled, skins)
    texels = encode_texels(options, inputs.character, poses)
    sk = inputs.character.skeleton
    both = measure_candidates(options, sk, skins, poses, texels, path)
    assert list(both) == ["half", "float"]
    for p in both:
        (alone,) = measure_candidates(options, sk, skins, poses, texels, path, [p]).values()
        assert np.array_equal(alone[0], both[p][0])
        for ea, eb in zip(alone[1], both[p][1], strict=True):
            for f in ("fit", "stored", "bounds_min", "bounds_max"):
                assert np.array_equal(getattr(ea, f), getattr(eb, f))
            assert ea.loop_gap == eb.loop_gap and ea.lod.keys() == eb.lod.keys()
            assert all(np.array_equal(ea.lod[k], eb.lod[k]) for k in ea.lod)


def test_bounded_midpoint_figures_are_every_vertex_s(tmp_path, monkeypatch):
    """On the compiled path, the max and p99 measured on the vertices whose bound may reach them are
    those of every vertex, bit for bit, and the bounds settle some multiples (the fan's errors grow
    along it, so the tip's vertices decide)."""
    monkeypatch.setenv("BONEVAT_KERNELS", "1")
    monkeypatch.setattr(grid_stage, "BOUNDED_MIN_VERTICES", 0)
    monkeypatch.setattr(grid_stage, "MIN_SUSPECTS", 8)
    path = _fan(tmp_path, 6.0)
    inputs = read_inputs([path], BakeOptions())
    ch, (clip,) = inputs.character, inputs.clips
    probe = rig_influences(ch)
    sizes = (diagonals(probe, rest_deltas(ch), 1), mesh_offsets(probe, 1))
    settled = 0
    for m in (1, 2, 3, 5, 8):
        grid = frame_grid(clip, 24.0 * m)
        times = grid_stage.midpoint_times(grid)
        full = grid_stage._worst_per_vertex("lbs", ch, clip, times, probe)
        bounded = grid_stage._worst_by_bounds("lbs", ch, clip, times, probe, (), sizes[1])
        monkeypatch.setattr(grid_stage, "REMEASURE_SHARES", True)
        again = grid_stage._worst_by_bounds("lbs", ch, clip, times, probe, (), sizes[1])
        monkeypatch.setattr(grid_stage, "REMEASURE_SHARES", False)
        assert (again is None) == (bounded is None)  # the whole array (the suspects read it)
        assert again is None or np.array_equal(again, bounded)
        if bounded is not None:
            settled += 1
            assert np.all(bounded >= full)  # measured where it decides, an upper bound elsewhere
            assert bounded.max() == full.max()
            assert np.percentile(bounded, 99) == np.percentile(full, 99)
        (figures,), _ = _midpoint_error("lbs", ch, clip, 24.0 * m, probe, sizes, ["fan"])
        rel = full / sizes[0][0]
        assert figures["max"] == float(rel.max()) and figures["p99"] == float(np.percentile(rel, 99))
    assert settled


@pytest.mark.parametrize("steps", [1, 4])
def test_candidate_roundings_in_blocks_are_the_whole_set_s(monkeypatch, steps):
    """Each vertex's candidates are its own: formed a block at a time they are the same integers,
    the counts stored as int16 (exact: every count lies within ±3 · 1,020)."""
    from bonevat.encode import optweights

    rng = np.random.default_rng(5)
    w = rng.random((1000, 4)) ** 3
    w[::7, 2:] = 0.0
    w = -np.sort(-w, axis=1)
    w /= w.sum(axis=1, keepdims=True)
    whole = optweights.block_candidates(w, 8, steps)
    monkeypatch.setattr(optweights, "CANDIDATE_BLOCK", 96)
    blocks = optweights.candidate_roundings(w, 8, steps)
    assert np.array_equal(whole[0], blocks[0]) and blocks[0].dtype == optweights.COUNT_DTYPE
    assert np.array_equal(whole[1], blocks[1]) and whole[1].dtype == blocks[1].dtype


def _chooser_inputs(seed: int, v: int, frames: int):
    """A weights chooser's inputs: ``v`` vertices of four sorted, normalised weights over 6 bones and
    ``frames`` poses of those bones, each an identity plus noise."""
    rng = np.random.default_rng(seed)
    w = rng.random((v, 4)) ** 3
    w = -np.sort(-w, axis=1)
    w /= w.sum(axis=1, keepdims=True)
    pos = rng.normal(size=(v, 3))
    bones = rng.integers(0, 6, (v, 4))
    deltas = np.repeat(np.eye(4)[None, None], frames, 0).repeat(6, 1)
    deltas[:, :, :3, :] += rng.normal(0, 0.2, (frames, 6, 3, 4))
    return pos, bones, w, deltas


def test_compiled_chooser_in_blocks_is_the_whole_set_s(monkeypatch):
    """The compiled chooser measures each vertex on its own: a block of vertices at a time it keeps
    the same roundings (bit for bit: no float is formed differently)."""
    from bonevat.encode import optweights

    pos, bones, w, deltas = _chooser_inputs(6, 700, 40)
    monkeypatch.setenv("BONEVAT_KERNELS", "1")
    whole = optweights.choose_roundings(pos, bones, w, deltas, 8, steps=4)
    monkeypatch.setattr(optweights, "CANDIDATE_BLOCK", 64)
    blocks = optweights.choose_roundings(pos, bones, w, deltas, 8, steps=4)
    assert all(np.array_equal(a, b) for a, b in zip(whole, blocks, strict=True))


def test_skin_in_blocks_is_skin_matrices_s(monkeypatch):
    """Skinning a block of vertices at a time gives skin_matrices' values bit for bit (each vertex's
    blend is its own), with and without leading frame axes."""
    from bonevat import accuracy
    from bonevat.decode import skin_matrices

    rng = np.random.default_rng(7)
    v = 500
    pos = rng.normal(size=(v, 3))
    bones = rng.integers(0, 5, (v, 4))
    w = rng.random((v, 4))
    w /= w.sum(axis=1, keepdims=True)
    mats = rng.normal(size=(2, 5, 4, 4))
    monkeypatch.setattr(accuracy, "SKIN_BLOCK", 64)
    for m in (mats, mats[0]):
        assert np.array_equal(accuracy.skin_in_blocks(pos, bones, w, m), skin_matrices(pos, bones, w, m))


def _same_metadata(a, b):
    """The two bakes' bonevat.json as written (every accuracy figure in it) and their bytes."""
    from bonevat.io.metadata import build_metadata, dumps

    files = {"texture": "x.exr", "meshes": "x.glb"}
    _same_bake(a, b)
    assert dumps(build_metadata(a, files)) == dumps(build_metadata(b, files))


@pytest.mark.parametrize("mode, precision", [("lbs", "auto"), ("matrix", "auto"), ("lbs", "float")])
def test_the_compiled_precision_stage_bakes_the_same(tmp_path, monkeypatch, mode, precision):
    """The kernels forced on: the float16 rounding by its kernel (:mod:`bonevat.kernels.halfs`),
    the accuracy pass's matrices formed by a kernel (:data:`bonevat.accuracy.COMPILED_TABLES`) and
    the weights chooser's groups measured in one pass over the poses
    (:data:`bonevat.encode.optweights.SHARED_POSES`, screened: 482 poses, more than SCREEN_AFTER)
    bake what the numpy rounding, numpy's matrices and each group measured apart bake, figures and
    all (bench_bake.py's library in small, at 60 fps; the poses made frames-last 128 at a time)."""
    from bonevat import accuracy
    from bonevat.encode import optweights
    from bonevat.kernels import halfs
    from bonevat.kernels import skin as skin_kernels

    monkeypatch.setenv("BONEVAT_KERNELS", "1")
    path = tmp_path / "library.glb"
    path.write_bytes(library_glb(LibrarySpec(63, 2, 120, 200)))
    options = BakeOptions(mode=mode, fps=60.0, precision=precision)
    poses = []
    real = skin_kernels.rounding_errors_of_groups

    def shared(items, clips, *args):
        poses.append(sum(len(c) for c in clips))
        return real(items, clips, *args)

    monkeypatch.setattr(skin_kernels, "rounding_errors_of_groups", shared)
    monkeypatch.setattr(skin_kernels, "GROUP_FRAMES", 2 * skin_kernels.FRAMES_PER_PASS)  # several
    fast = bake(path, options)
    assert optweights.SCREEN_POSES in poses and max(poses) > optweights.SCREEN_AFTER
    monkeypatch.setattr(accuracy, "COMPILED_TABLES", False)
    monkeypatch.setattr(optweights, "SHARED_POSES", False)
    monkeypatch.setattr(halfs, "to_half_bits", lambda values: None)
    _same_metadata(fast, bake(path, options))


@pytest.mark.parametrize("kernels", ["0", "1"])
def test_the_chooser_over_clips_is_the_chooser_over_their_concatenation(monkeypatch, kernels):
    """The bake hands the chooser its clips' poses as :class:`bonevat.encode.optweights.ClipFrames`
    (no concatenated copy): the same roundings as over the concatenated array, on either path, with
    the poses screened (300 poses in clips of 7 to 120, passes cut at each clip's end)."""
    from bonevat.encode import optweights

    monkeypatch.setenv("BONEVAT_KERNELS", kernels)
    pos, bones, w, deltas = _chooser_inputs(11, 500, 300)
    cuts = [0, 7, 120, 181, 300]
    clips = optweights.ClipFrames(np.split(deltas, cuts[1:-1]))
    assert len(clips) == 300 and np.array_equal(np.asarray(clips), deltas)
    for steps in (1, 4):
        whole = optweights.choose_roundings(pos, bones, w, deltas, 8, steps=steps)
        parts = optweights.choose_roundings(pos, bones, w, clips, 8, steps=steps)
        assert all(np.array_equal(a, b) for a, b in zip(whole, parts, strict=True))
