"""verify's compiled chain (bonevat.verify_kernel, bonevat.kernels.linear.chain_kernel) takes
shortcuts that change no figure: states provably equal to another are blended once and their step
is not measured, position states are blended without the leading zero (state_point), the
tables' times are padded to whole vector steps, several chunks are measured in one kernel call
(bonevat.verify.CHAIN_GROUP_CHUNKS), and the rig is posed for several chunks' times at once
(bonevat.verify.SAMPLE_BLOCK_TIMES). Each is turned off here and the report compared.

Equalities are exact: a shared state is the same operations on the same values; state_point's
blends differ from skin_point's in the sign of a zero only, which no figure sees (they read the
states through differences, squared); padded columns are never read; a group's chunks are sampled
and tabled alone and each time's column is blended alone, so grouping changes no operand; the rig's
hierarchy path poses each time with operations of that time alone.
"""

from __future__ import annotations

import numpy as np
import pytest
from rigs import axis_angle, strip_mesh

import bonevat.verify as verify_module
import bonevat.verify_kernel as verify_kernel
from bonevat.bake import BakeOptions, bake
from bonevat.io.bake_reader import read_bake
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.kernels.linear import skin_point, state_point
from bonevat.output import write_bake
from bonevat.verify import verify


def _mixed_rig(vertices: int = 240, bones: int = 5) -> bytes:
    """A chain of ``bones`` joints along +y and one mesh with normals whose vertices have one
    influence of weight 1 (S0 = S1 = S2), two (top 4 = source, decoded weights rounded), or six
    (the top 4 drop two: S1 ≠ S0), a third each, in pairs of consecutive vertices with the same
    influences (runs the chain blends once, verify_kernel.SETS); one clip of LINEAR rotations and a
    root that travels."""
    rng = np.random.default_rng(5)
    b = GltfBuilder()
    nodes, parent = [], None
    for i in range(bones):
        parent = b.node(f"j{i}", parent, translation=[0, 0 if i == 0 else 0.5, 0])
        nodes.append(parent)
    pos = np.stack(
        [rng.normal(0, 0.2, vertices), rng.uniform(0, 0.5 * bones, vertices), rng.normal(0, 0.2, vertices)], 1
    )
    near = np.argsort(np.abs(pos[:, 1:2] - 0.5 * np.arange(bones)[None]), axis=1)
    joints = np.zeros((vertices, 8), np.int64)
    weights = np.zeros((vertices, 8))
    for v in range(vertices):
        if v % 2:
            joints[v], weights[v] = joints[v - 1], weights[v - 1]
            continue
        n = (1, 2, 6)[v // 2 % 3]
        k = min(n, bones)
        joints[v, :k] = near[v, :k]
        weights[v, :k] = rng.dirichlet(np.ones(k)) if k > 1 else 1.0
    nrm = pos * [1, 0, 1]
    extra = {"NORMAL": b.accessor(nrm / np.linalg.norm(nrm, axis=1, keepdims=True))}
    prim = strip_mesh(b, joints, weights, pos, extra)
    b.node("body", mesh=b.mesh("body", [prim]), skin=0)
    bind = np.repeat(np.eye(4)[None], bones, 0)
    bind[:, 1, 3] = 0.5 * np.arange(bones)
    b.skin(nodes, np.linalg.inv(bind))
    t = np.linspace(0.0, 1.5, 16)
    axes = rng.normal(size=(bones, 3))
    channels = [
        (n, "rotation", "LINEAR", t, axis_angle(axes[i], 0.5 * np.sin(3 * t + i)))
        for i, n in enumerate(nodes)
    ]
    channels.append((nodes[0], "translation", "LINEAR", t, np.stack([1.5 * t, 0 * t, 0.2 * t], 1)))
    b.animation("sway", channels)
    return b.glb()


def _arrays(report) -> list:
    return [
        (m.per_frame_rel, m.per_vertex_rel, m.errors_at_worst, m.positions_at_worst, m.worst_time)
        for c in report.clips
        for m in c.meshes
    ]


@pytest.mark.parametrize(
    ("mode", "root"), [("lbs", "keep"), ("matrix", "keep"), ("lbs", "extract"), ("dqs", "keep")]
)
def test_shortcuts_off_give_the_same_report(tmp_path, monkeypatch, mode, root):
    """Every figure of the report and the arrays behind it, with each shortcut off and with all on:
    equal. The bake exercises every shortcut (S1 and S2 shared on the single-influence vertices,
    S1 blended apart on the six-influence ones, with and without root curves) and the figures are
    far from zero; the pairs of vertices with the same influences are runs the chain blends once
    (SETS). The budget makes chunks of 4 times (46 frames and 45 midpoints: 12 chunks each,
    the last shorter), measured 3 to a kernel call against one per call; the rig's deltas are posed
    for all 46 times at once (SAMPLE_BLOCK_TIMES) against chunk by chunk and 8 times at a time."""
    src = tmp_path / "mixed.glb"
    src.write_bytes(_mixed_rig())
    out = write_bake(bake(src, BakeOptions(mode=mode, fps=30, root_motion=root)), tmp_path / f"{mode}-{root}")
    assert (read_bake(out).meta.get("root_motion") or {}).get("mode", "keep") == root
    budget = 4 * 240 // verify_module.CHAIN_BUDGET_SCALE  # 240 vertices: 4 times per chunk
    monkeypatch.setattr(verify_module, "CHAIN_GROUP_CHUNKS", 3)
    runs, real = [], verify_kernel.influence_runs
    monkeypatch.setattr(verify_kernel, "influence_runs", lambda *a: runs.append(real(*a)) or runs[-1])
    on = verify(out, budget=budget)
    assert all(0.5 < (r > 0).mean() < 1 for r in runs) and len(runs) == (mode != "dqs")  # most pairs are runs
    assert on.to_dict()["max_rel_error"] > 1e-4 and on.to_dict()["sources"]["influences"] > 1e-4
    for module, name, value in (
        (verify_kernel, "SHARED", False),
        (verify_kernel, "SETS", False),
        (verify_kernel, "WIDTH_STEP", 1),
        (verify_module, "CHAIN_GROUP_CHUNKS", 1),
        (verify_module, "SAMPLE_BLOCK_TIMES", 0),
        (verify_module, "SAMPLE_BLOCK_TIMES", 8),
    ):
        with monkeypatch.context() as m:
            m.setattr(module, name, value)
            off = verify(out, budget=budget)
        assert off.to_dict() == on.to_dict(), name
        for a, b in zip(_arrays(off), _arrays(on), strict=True):
            for x, y in zip(a, b, strict=True):
                np.testing.assert_array_equal(x, y, err_msg=name)


def _blend_cases(seed: int, dtype, rows: int = 12, counts=range(1, 7)):
    """The blend tests' set-up: a table of 8 bones × rows × 37 times holding zeros of either sign
    (the one place skin_point and state_point may differ) beside normal values, a point, and for
    each count of influences, without and with a first weight of 1, (count, ones, bones, weights)."""
    rng = np.random.default_rng(seed)
    times, bones = 37, 8
    tab = rng.normal(size=(bones, rows, times)).astype(dtype)
    tab[:, :, :5] = -0.0
    tab[:, :, 5:9] = 0.0
    point = rng.normal(size=3).astype(dtype)
    cases = []
    for n in counts:
        for ones in (False, True):
            nzb = rng.permutation(bones)[:6].astype(np.int64)
            nzw = rng.uniform(0.05, 1.0, size=6).astype(dtype)
            if ones:
                nzw[0] = 1
            cases.append((n, ones, nzb, nzw))
    return tab, point, cases


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_state_point_is_skin_point_but_for_the_sign_of_zero(dtype):
    """state_point against skin_point for 1 to 6 influences, weights of 1 among them, and tables
    holding signed zeros: equal as numbers (array_equal counts −0 equal to +0), so every difference
    of states, and its square, is the same."""
    tab, point, cases = _blend_cases(9, dtype)
    times = tab.shape[2]
    for n, ones, nzb, nzw in cases:
        got, want = np.empty((3, times), dtype), np.empty((3, times), dtype)
        acc = np.empty((12, times), dtype)
        state_point(tab, nzb, nzw, n, *point, acc, got)
        skin_point(tab, nzb, nzw, n, *point, acc, want)
        np.testing.assert_array_equal(got, want, err_msg=f"{n} influences, weight 1: {ones}")
        assert np.abs(want[:, 9:]).max() > 0.1


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_chain_state_is_state_point_and_skin_point_bit_for_bit(dtype):
    """chain_state (the chain's states, read by bone index into a (K, 3, W) array) against
    state_point (shared) and skin_point (not shared) into their own (3, W) arrays, for 1 to 6
    influences, weights of 1 among them and signed zeros in the tables: the same operations in the
    same order, so the same bits (compared as bytes, so a zero's sign counts)."""
    from bonevat.kernels.linear import chain_state

    tab, point, cases = _blend_cases(11, dtype)
    times = tab.shape[2]
    for n, ones, nzb, nzw in cases:
        acc = np.empty((12, times), dtype)
        for shared, spec in ((True, state_point), (False, skin_point)):
            want = np.empty((3, times), dtype)
            spec(tab, nzb, nzw, n, *point, acc, want)
            got = np.full((4, 3, times), np.nan)
            chain_state(shared, tab, nzb, nzw, n, *point, acc, got, 2)
            assert got[2].astype(dtype).tobytes() == want.tobytes(), (n, ones, shared)
            assert np.isnan(got[[0, 1, 3]]).all()  # the other states untouched


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_stored_blend_applied_is_chain_state_and_skin_vector_bit_for_bit(dtype):
    """set_blend (a blend formed once and stored, for a run of vertices) then set_point against
    chain_state (shared and not), and set_blend (not shared) then set_vector against skin_vector
    (the normals), for 0 to 6 influences, weights of 1 among them and signed zeros in the tables:
    the same operations in the same order, a value stored and read back unchanged, so the same bits
    (compared as bytes); the blend's other slots are untouched."""
    from bonevat.kernels.linear import chain_state, set_blend, set_point, set_vector, skin_vector

    tab, point, cases = _blend_cases(14, dtype, counts=range(7))
    tab9, normal, _ = _blend_cases(15, dtype, rows=9, counts=())
    times = tab.shape[2]
    for n, ones, nzb, nzw in cases:
        for shared in (True, False):
            want = np.full((2, 3, times), np.nan)
            chain_state(shared, tab, nzb, nzw, n, *point, np.empty((12, times), dtype), want, 1)
            m = np.full((3, 12, times), np.nan, dtype)
            set_blend(shared, tab, nzb, nzw, n, m, 1)
            assert np.isnan(m[[0, 2]]).all()
            got = np.full((2, 3, times), np.nan)
            set_point(m, 1, *point, got, 1)
            assert got[1].tobytes() == want[1].tobytes(), (n, ones, shared)
        want = np.empty((3, times), dtype)
        skin_vector(tab9, nzb, nzw, n, *normal, np.empty((9, times), dtype), want)
        m9 = np.full((2, 9, times), np.nan, dtype)
        set_blend(False, tab9, nzb, nzw, n, m9, 0)
        got = np.empty((3, times), dtype)
        set_vector(m9, 0, *normal, got)
        assert got.tobytes() == want.tobytes(), (n, ones, "vector")
        assert n == 0 or np.abs(want[:, 9:]).max() > 0.1


def test_influence_lists_are_what_nonzero_and_same_blend_gather():
    """influence_lists (gathered once per mesh) against the kernels nonzero and same_blend called
    per vertex (what the chain called before): the same bones and weights in the same order, the
    same counts and the same sharing, on weights with zeros of both signs, NaN, ±inf, lone weights
    of 1 and rows that repeat another set's."""
    from bonevat.kernels.linear import nonzero, same_blend
    from bonevat.verify_kernel import influence_lists

    rng = np.random.default_rng(12)
    v = 400
    bones = [rng.integers(0, 9, (v, k)).astype(np.int64) for k in (8, 4, 4)]
    values = [0.0, -0.0, 0.25, 0.5, 1.0, np.nan, np.inf, -np.inf, 0.3]
    weights = [rng.choice(values, (v, k)) for k in (8, 4, 4)]
    for i in (1, 2):  # a third of the rows repeat the set before (shared), some with their zeros elsewhere
        rows = rng.random(v) < 0.3
        bones[i][rows], weights[i][rows] = bones[i - 1][rows, :4], weights[i - 1][rows, :4]
        lone = rng.random(v) < 0.2
        weights[i - 1][lone] = 0.0
        weights[i - 1][lone, 1] = 1.0
        weights[i][lone] = 0.0
        weights[i][lone, 1] = 1.0
        bones[i][lone, 1] = bones[i - 1][lone, 1]
    cols, counts, same = influence_lists(tuple(bones), tuple(weights))
    assert cols.dtype == np.int8 and counts.dtype == np.int8
    lists = []
    for i in range(3):
        nzb, nzw = np.empty(8, np.int64), np.empty(8)
        got = []
        for u in range(v):
            n = nonzero(bones[i], weights[i], u, nzb, nzw)
            assert counts[i, u] == n
            c = cols[i, u, :n]
            np.testing.assert_array_equal(bones[i][u, c], nzb[:n])
            assert weights[i][u, c].tobytes() == nzw[:n].tobytes()
            got.append((nzb[:n].copy(), nzw[:n].copy(), n))
        lists.append(got)
    for i in range(2):
        want = [same_blend(*a, *b) for a, b in zip(lists[i], lists[i + 1], strict=True)]
        np.testing.assert_array_equal(same[i], want)
        assert 0 < same[i].sum() < v


def test_segment_max_is_numpys_max_and_argmax():
    """segment_max over a segment of e against numpy's max and argmax of that slice: ties (the first
    wins), a NaN (the first NaN wins), +inf, segments of 0 to 9 values at every offset."""
    from bonevat.kernels.linear import segment_max

    rng = np.random.default_rng(13)
    for trial in range(300):
        e = rng.choice([0.0, 0.5, 1.0, 2.0, 2.0], 40) * rng.choice([1.0, 1.0, 3.0], 40)
        if trial % 5 == 1:
            e[rng.integers(0, 40, 2)] = np.nan
        if trial % 5 == 2:
            e[rng.integers(0, 40)] = np.inf
        a = int(rng.integers(0, 30))
        b = a + int(rng.integers(0, 10))
        best, arg = segment_max(e, a, b)
        if b == a:
            assert (best, arg) == (-np.inf, 0)
            continue
        want = e[a:b]
        assert np.array_equal(best, want.max(), equal_nan=True), trial
        assert arg == int(np.argmax(want)), trial


def test_a_group_gives_each_chunk_its_own_figures():
    """chain_errors over three chunks joined (7, 5 and 9 times: padded once, to 32) against each
    chunk measured alone: each chunk's error and velocity rows, its per-time maxima, its per-vertex
    maxima and their times (counted from the chunk's start), and its decoded positions at every
    time, equal; the group's step maxima are the largest of the chunks'. Random tables and a
    mixed skin (1 to 4 influences), so every figure differs between chunks."""
    from types import SimpleNamespace

    from bonevat.verify_kernel import MeshChain, Tables, join
    from bonevat.verify_kernel import chain_errors as measure

    rng = np.random.default_rng(4)
    v, b = 50, 6
    bones = np.stack([rng.permutation(b)[:4] for _ in range(v)])
    weights = rng.dirichlet(np.ones(4), size=v) * (np.arange(4) < rng.integers(1, 5, size=(v, 1)))
    weights /= weights.sum(1, keepdims=True)
    pos = rng.normal(size=(v, 3))
    mv = SimpleNamespace(
        positions64=pos, positions32=pos.astype(np.float32), normals64=None, normals32=None,
        src_bones=bones, src_weights=weights, top_bones=bones, top_weights=weights,
        bones=bones, weights32=weights.astype(np.float32),
    )  # fmt: skip

    def tables(t):
        f64 = [rng.normal(size=(b, 12, t)) for _ in range(4)]
        f32 = [rng.normal(size=(b, 12, t)).astype(np.float32) for _ in range(2)]
        zeros = (np.zeros((0, 9, t)), np.zeros((0, 9, t), np.float32))
        return Tables((f64[0], f64[1], f64[2], zeros[0], f64[3], f32[0], zeros[1], f32[1]), t)

    def copied(out):
        return (
            out.err.copy(), out.verr.copy(), [r.copy() for r in out.reduced], list(out.step_max),
            [out.positions(k) for k in range(len(out.err))],
        )  # fmt: skip

    chunks = [tables(t) for t in (7, 5, 9)]
    mesh = MeshChain(mv, normals=False)
    alone = [copied(measure(mesh, join([c]), 0.01)[0]) for c in chunks]
    group = [copied(out) for out in measure(mesh, join(chunks), 0.01)]
    for (err, verr, red, _, pos_a), (gerr, gverr, gred, _, pos_g) in zip(alone, group, strict=True):
        np.testing.assert_array_equal(gerr, err)
        np.testing.assert_array_equal(gverr, verr)
        for x, y in zip(gred, red, strict=True):
            np.testing.assert_array_equal(x, y)
        for x, y in zip(pos_g, pos_a, strict=True):
            np.testing.assert_array_equal(x, y)
    assert group[0][3] == [max(s) for s in zip(*(a[3] for a in alone), strict=True)]
    assert len({a[2][2].tobytes() for a in alone}) == 3  # the chunks' worst times differ


def _run_mesh(bones: int):
    """Vertices in runs that share their influence lists and neighbours that must not: (src bones,
    src weights, top bones, top weights, decoded bones, decoded float32 weights) rows, and each
    row's expected run mark (0 alone, 1 first of a run, 2 in it): a run is consecutive rows of one
    list, and the list with a zero weight inside it is the list without (its gathered influences)."""
    src = [
        ([1, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0]),  # a lone weight of 1
        ([2, 0, 0, 0, 0, 0], [0.75, 0, 0, 0, 0, 0]),  # a lone weight that is not 1
        ([2, 4, 0, 0, 0, 0], [0.25, 0.75, 0, 0, 0, 0]),
        ([2, 4, 0, 0, 0, 0], [0.5, 0.5, 0, 0, 0, 0]),  # the same bones, other weights
        ([4, 2, 0, 0, 0, 0], [0.5, 0.5, 0, 0, 0, 0]),  # the same weights, the bones in another order
        ([4, 3, 2, 0, 0, 0], [0.5, -0.0, 0.5, 0, 0, 0]),  # a zero weight inside the list: as (4, 2)
        ([0, 1, 2, 3, 0, 0], [0.125, 0.25, 0.25, 0.375, 0, 0]),
        ([0, 1, 2, 3, 4, 5], [0.1, 0.2, 0.1, 0.3, 0.2, 0.1]),  # six: the top 4 drop two
        ([0, 1, 2, 0, 0, 0], [0.0, 0.0, 0.0, 0, 0, 0]),  # no influence of nonzero weight
    ]
    same_as = [0, 1, 2, 3, 4, 4, 6, 7, 8]
    rows, labels = [], []
    for length, kind in [
        (3, 0),
        (1, 1),
        (2, 2),
        (1, 3),
        (4, 4),
        (2, 5),
        (1, 4),
        (5, 6),
        (3, 7),
        (2, 8),
        (1, 0),
    ]:
        b, w = (np.array(x) for x in src[kind])
        top = np.argsort(-w, kind="stable")[:4]
        tb, tw = b[top], w[top] / max(w[top].sum(), 1e-30)
        qw = np.round(tw * 255) / 255  # decoded weights: 8-bit steps, as a bake's
        rows += [(b % bones, w, tb % bones, tw, tb % bones, qw.astype(np.float32))] * length
        labels += [same_as[kind]] * length
    again = np.diff(labels, prepend=-1) == 0
    marks = np.where(again, 2, np.where(np.append(again[1:], False), 1, 0))
    return [np.array(c) for c in zip(*rows, strict=True)], marks


@pytest.mark.parametrize("shared", [True, False])
def test_runs_of_shared_lists_give_each_vertex_its_own_bits(monkeypatch, shared):
    """chain_errors with a run of vertices that share their influence lists blended once
    (verify_kernel.SETS) against every vertex blended alone: every figure equal as bytes (err, the
    normals' angles, the velocity error, the step maxima, the per-time and per-vertex maxima and
    their times). Runs of 2 to 5 beside vertices alone; neighbours with the same bones but other
    weights, the same weights on bones in another order (neither a run), a zero weight inside a
    list (a run with the list that lacks it: the same blend), no influence of nonzero weight, six
    influences (top 4 apart), a lone weight not 1; positions and normals differ within a run;
    normals, velocity and root curves on; groups whose widths sit at every edge of WIDTH_STEP (1,
    15, 16, 17, 31, 32 and 33 times, alone and joined). Equal bits follow from the same operations
    on the same values in the same order: set_blend stores the entries chain_state keeps in
    registers, and a float64 or float32 stored and read back is the same value."""
    from types import SimpleNamespace

    from bonevat.verify_kernel import MeshChain, Tables, influence_lists, influence_runs, join
    from bonevat.verify_kernel import chain_errors as measure

    monkeypatch.setattr(verify_kernel, "SHARED", shared)
    rng = np.random.default_rng(21)
    b = 6
    (sb, sw, tb, tw, qb, qw), marks = _run_mesh(b)
    v = len(sb)
    pos = rng.normal(size=(v, 3))
    nrm = rng.normal(size=(v, 3))
    mv = SimpleNamespace(
        positions64=pos, positions32=pos.astype(np.float32), normals64=nrm, normals32=nrm.astype(np.float32),
        src_bones=sb, src_weights=sw, top_bones=tb, top_weights=tw, bones=qb, weights32=qw,
    )  # fmt: skip
    bones = (sb, tb, qb)
    weights = (sw, tw, qw.astype(np.float64))
    np.testing.assert_array_equal(influence_runs(influence_lists(bones, weights), bones, weights), marks)

    def tables(t):
        f64 = [rng.normal(size=(b, 12, t)) for _ in range(4)]
        f32 = [rng.normal(size=(b, 12, t)).astype(np.float32) for _ in range(2)]
        cof, gpu_n = rng.normal(size=(b, 9, t)), rng.normal(size=(b, 9, t)).astype(np.float32)
        return Tables((f64[0], f64[1], f64[2], cof, f64[3], f32[0], gpu_n, f32[1]), t)

    def curves(t):
        return [rng.normal(size=(t, 3)) * 0.1 for _ in range(3)]

    def figures(sets, group, roots, joined=False):
        monkeypatch.setattr(verify_kernel, "SETS", sets)
        mesh = MeshChain(mv, normals=True)
        assert (mesh.lists[3] > 0).any() == sets
        if joined:  # every vertex in one run: wrong, and the figures must show it
            mesh.lists = (*mesh.lists[:3], np.append(np.int8(1), np.full(v - 1, 2, np.int8)))
        got = []
        for out in measure(mesh, join(group), 0.01, roots):
            got += [out.err, out.nerr, out.verr, np.array(out.step_max), *out.reduced]
        return [np.ascontiguousarray(a).tobytes() for a in got]

    for sizes in [(1,), (15,), (16,), (17,), (31,), (32,), (33,), (15, 1), (16, 17), (1, 31, 1)]:
        group = [tables(t) for t in sizes]
        for roots in (None, [curves(t) for t in sizes]):
            on, off = figures(True, group, roots), figures(False, group, roots)
            assert on == off, (sizes, roots is not None)
            assert len(set(on[0][i : i + 8] for i in range(0, 8 * v, 8))) > v // 2  # vertices differ
    assert figures(True, group, roots, joined=True)[:3] != on[:3]
