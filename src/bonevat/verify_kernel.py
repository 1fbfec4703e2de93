"""verify's chain for lbs and matrix bakes as one compiled kernel
(:func:`bonevat.kernels.linear.chain_kernel`), and the tables it reads.

The states of :mod:`bonevat.verify` (S0 the rig's blend with the source's weights, S1 with the
top 4, S2, S3 and S4 the rig's deltas, the texels at t and the interpolated texels with the decoded
weights, all float64; S5 the float32 decoder) are linear in per-bone 3×4 matrices. Per vertex the
kernel blends each state's matrices over the vertex's influences, applies the blend to the vertex,
and reduces the states at once to verify's figures: the error |S5 − S0|, each step's largest
distance, the normals' angle and the velocity error, so no (T, V, 3) state is ever stored. Tables
hold the chunk's times as their innermost axis, padded to a multiple of :data:`WIDTH_STEP`, so every
loop over the times vectorises with no scalar remainder.

Fewer blends: a vertex whose top 4 influences are its source influences has S1 = S0, and one whose
decoded weights equal them too (a lone influence of weight 1, the common case) has S2 = S1: the
kernel blends such a state once and skips its step, whose distances are zero (see
:func:`bonevat.kernels.linear.chain_kernel`, ``shared``). S3 and S4 never coincide bit for bit in
practice (at a frame the interpolation still rounds, and an extracted root motion moves S4 alone),
so both are blended.

Runs of vertices: consecutive vertices whose influence lists are the same bit for bit (a ring of a
tube, the rest of a bone's vertices; the held-out character: 34,122 of 34,158 vertices in 486 runs)
take the same blends of the same table rows, so the kernel blends each state once per run and
applies it to each vertex's own position (:func:`influence_runs`, :data:`SETS`): the operations of a
blend per vertex in their order, so every figure keeps its bits.

Chunks in groups: verify samples and tables each chunk of times alone (:func:`chain_tables`) and
measures :data:`bonevat.verify.CHAIN_GROUP_CHUNKS` of them in one call (:func:`join`,
:func:`chain_errors`), whose per-vertex fixed work (the influences gathered, each time loop set up)
is then spread over more times; each chunk's figures come back as its own
:class:`~bonevat.verify_blocks.ChunkErrors` (its rows of the errors, its own maxima and argmaxes), so
verify reduces them chunk by chunk as before and every figure keeps its bits.

One thread: a parallel version (numba prange over blocks of 1,024 vertices)
measured no faster on this machine's 2 cores beside other work (a heldout-sized chunk, 61 times ×
34,158 vertices: 0.77–1.40 s against 0.91–1.09 s wall, load average 11), nor did two later ones on
verify of the whole character at 75 fps (``bench/bench_decoder.py --verify-only --against e1babf4``
beside other work; medians, wall / CPU, threaded against one thread, the reports equal bit for bit):
numba prange over blocks of 1,024 (its omp layer) 31.8 / 20.2 s against 25.3 / 18.8 s (load 2.8–5.5);
two Python threads taking blocks of 2,048 as they came free 19.3 / 17.4 s against 22.4 / 17.0 s
(2 rounds, load 5.4–4.1) and 16.8 / 17.0 s against 17.6 / 17.6 s (3 rounds, load 3.6–2.9).

S5 and its normals are the compiled decoder's operations on the compiled decoder's tables
(:func:`bonevat.decode.compiled.linear_tables`): the normals by the decoder's ``skin_vector``, bit
for bit, and the positions, like every position state, by ``state_point``, the decoder's
``skin_point`` without the blend's leading zero (the same values but for the sign of a zero, which
no figure reads: they take the states' differences, squared).
The float64 states, like the decoder, skip influences of zero weight (they add an exact zero) and
blend before applying; they differ from the whole-mesh products (BLAS, another order of
the same float64 sums) within float64 rounding (tests/test_verify_chunks.py).
"""

from __future__ import annotations

from itertools import pairwise
from typing import NamedTuple

import numpy as np

from bonevat.decode import affine_components, root_apply
from bonevat.decode.compiled import blend_tables, linear_tables
from bonevat.kernels.linear import chain_kernel
from bonevat.verify_blocks import ChunkErrors

#: The tables' times are padded to a multiple of this (zeros), so the kernel's loops over them run in
#: whole vector steps (four float64 or eight float32 lanes, unrolled) with no scalar remainder.
WIDTH_STEP = 16
#: States shared where provably equal (see :func:`chain_kernel`); False blends every state (tests).
SHARED = True
#: A run of consecutive vertices with the same influence lists is blended once (see
#: :func:`influence_runs`); False blends every vertex's states alone (tests).
SETS = True


class Tables(NamedTuple):
    """A chunk's tables (:func:`chain_tables`) and its count of times."""

    arrays: tuple
    times: int


class Group(NamedTuple):
    """Chunks' tables joined along the times (:func:`join`), padded to a multiple of
    :data:`WIDTH_STEP`: arrays as :func:`chain_kernel` takes them, and each chunk's first time
    (``segments``, then the total)."""

    arrays: tuple
    segments: np.ndarray

    @property
    def times(self) -> int:
        return int(self.segments[-1])


def _time_inner(components: np.ndarray) -> np.ndarray:
    """(R, C, T, B) per-bone components → (B, R · C, T) contiguous: the kernel's tables."""
    r, c, t, b = components.shape
    return np.ascontiguousarray(components.transpose(3, 0, 1, 2)).reshape(b, r * c, t)


def _matrices(m: np.ndarray) -> np.ndarray:
    """(T, B, R, C) matrices → (B, R · C, T)."""
    return _time_inner(np.moveaxis(m, (-2, -1), (0, 1)))


def _curve(motion: np.ndarray | None, times: int) -> np.ndarray:
    """(4, T) rows cos yaw, sin yaw, x, z of a (T, 3) root motion (x, z, yaw); zeros without one."""
    if motion is None:
        return np.zeros((4, times))
    yaw = motion[:, 2]
    return np.stack(
        [np.array([np.cos(a) for a in yaw]), np.array([np.sin(a) for a in yaw]), motion[:, 0], motion[:, 1]]
    )


class MeshChain:
    """A mesh's vertices as :func:`chain_kernel` reads them (contiguous, bones int64, weights in
    each state's dtype), prepared once for every chunk verify measures. ``linear``: verify
    measures the mesh with the kernel (a subclass may say False: the whole-mesh path)."""

    linear = True

    def __init__(self, mv, normals: bool):
        def c(a, dtype):
            return np.ascontiguousarray(a, dtype=dtype)

        self.vertices = len(mv.positions64)
        self.normals = normals
        self.pos64, self.pos32 = c(mv.positions64, np.float64), c(mv.positions32, np.float32)
        self.nrm64 = c(mv.normals64, np.float64) if normals else np.zeros((0, 3))
        self.nrm32 = c(mv.normals32, np.float32) if normals else np.zeros((0, 3), np.float32)
        self.src_bones, self.src_w = c(mv.src_bones, np.int64), c(mv.src_weights, np.float64)
        self.top_bones, self.top_w = c(mv.top_bones, np.int64), c(mv.top_weights, np.float64)
        self.q_bones = c(mv.bones, np.int64)
        self.q_w64, self.q_w32 = c(mv.weights32, np.float64), c(mv.weights32, np.float32)
        bones = (self.src_bones, self.top_bones, self.q_bones)
        weights = (self.src_w, self.top_w, self.q_w64)
        lists = influence_lists(bones, weights)
        runs = influence_runs(lists, bones, weights) if SETS else np.zeros(self.vertices, np.int8)
        self.lists = (*lists, runs)
        self._buffers: dict[str, np.ndarray] = {}

    @property
    def arrays(self) -> tuple:
        """The vertices as :func:`chain_kernel` takes them."""
        return (
            self.pos64, self.nrm64, self.src_bones, self.src_w, self.top_bones, self.top_w,
            self.q_bones, self.q_w64, self.pos32, self.nrm32, self.q_w32, self.lists,
        )  # fmt: skip

    def buffer(self, name: str, shape: tuple) -> np.ndarray:
        """A float64 array of ``shape`` kept for the next call of the same name: the (T, V) figures
        of a group are read (and what stays copied) before the next group is measured, and reusing
        their memory spares the system a fresh mapping, and its page faults, per group."""
        size = int(np.prod(shape))
        held = self._buffers.get(name)
        if held is None or held.size < size:
            held = self._buffers[name] = np.empty(size)
        return held[:size].reshape(shape)

    def release(self) -> None:
        """Drop the arrays :meth:`buffer` keeps (a clip's frames or midpoints are done)."""
        self._buffers.clear()

    def check(self, bones: int) -> None:
        for b in (self.src_bones, self.top_bones, self.q_bones):
            if b.size and (b.min() < 0 or b.max() >= bones):
                raise IndexError(f"bone indices must lie in [0, {bones})")


def _gathered(weights: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The columns of each row's influences of nonzero weight, left to right, then zeros ((V, width)
    int8), and their counts (V,) int8: what :func:`bonevat.kernels.linear.nonzero` gathers, whose
    test ``w != w − w`` is ``w != 0`` (true for NaN and ±inf too, false for ±0)."""
    v, k = weights.shape
    keep = weights != 0
    cols = np.zeros((v, width), np.int8)
    cols[:, :k] = np.argsort(~keep, axis=1, kind="stable")
    counts = keep.sum(axis=1)
    cols[np.arange(width)[None, :] >= counts[:, None]] = 0
    return cols, counts.astype(np.int8)


def influence_lists(bones: tuple, weights: tuple) -> tuple:
    """The chain kernel's per-vertex influence lists (see :func:`bonevat.kernels.linear.chain_kernel`,
    ``lists``), gathered once per mesh rather than per vertex in every call, for the source's, top-4
    and decoded influences (bones and weights, each (V, K ≤ 127)): the columns of each vertex's
    influences of nonzero weight (3, V, width) int8, their counts (3, V) int8, and where two lists
    are the same bones with the same weights in the same order (``same_blend``: source and top 4,
    top 4 and decoded), (2, V); a NaN weight is never the same as another (NaN ≠ NaN), as there.
    A byte a column: the lists add about a tenth of the mesh's influence arrays to verify's memory."""
    width = max(b.shape[1] for b in bones)
    if width > 127:
        raise ValueError(f"{width} influences per vertex: the chain's lists hold at most 127")
    lists = [_gathered(w, width) for w in weights]

    def gathered(i):  # bones and weights in list order, zeros past the count
        cols, counts = lists[i]
        past = np.arange(width)[None, :] >= counts[:, None]
        k = bones[i].shape[1]
        b = np.where(past, 0, np.take_along_axis(bones[i], np.minimum(cols, k - 1), 1))
        w = np.where(past, 0, np.take_along_axis(weights[i], np.minimum(cols, k - 1), 1))
        return counts, b, w

    same = []
    for i in range(2):
        (na, ba, wa), (nb, bb, wb) = gathered(i), gathered(i + 1)
        same.append((na == nb) & np.all(ba == bb, axis=1) & np.all(wa == wb, axis=1))
    return (
        np.ascontiguousarray(np.stack([c for c, _ in lists])),
        np.ascontiguousarray(np.stack([n for _, n in lists])),
        np.stack(same),
    )


def influence_runs(lists: tuple, bones: tuple, weights: tuple) -> np.ndarray:
    """Runs of consecutive vertices whose three influence lists (:func:`influence_lists`: the
    source's, top-4 and decoded bones and weights of nonzero weight, in list order) are the same,
    bit for bit: (V,) int8, 0 for a vertex alone, 1 for a run's first vertex, 2 for the others of
    its run. Every state of the chain is then the same blend of the same table rows, applied to
    each vertex's own position (and normal), so :func:`chain_kernel` blends it once per run
    (:func:`bonevat.kernels.linear.set_blend`) and applies it per vertex, with the operations and
    bits of a blend per vertex. Weights are compared by their bits (a NaN weight is in a run only
    with the same NaN), bones as integers; zeros of either sign are outside the lists."""
    cols, counts, _ = lists
    v = len(counts[0])
    if v < 2:
        return np.zeros(v, np.int8)
    width = cols.shape[2]
    again = np.ones(v - 1, bool)  # vertex v + 1 has the same lists as vertex v
    for i in range(3):
        again &= counts[i][1:] == counts[i][:-1]
        past = np.arange(width)[None, :] >= counts[i][:, None]
        c = np.minimum(cols[i], bones[i].shape[1] - 1)
        b = np.where(past, 0, np.take_along_axis(bones[i], c, 1))
        w = np.ascontiguousarray(np.take_along_axis(weights[i], c, 1), np.float64).view(np.int64)
        w[past] = 0
        again &= np.all(b[1:] == b[:-1], axis=1) & np.all(w[1:] == w[:-1], axis=1)
    again = np.concatenate([[False], again])
    runs = np.where(again, 2, 0).astype(np.int8)
    runs[:-1][~again[:-1] & again[1:]] = 1
    return runs


def chain_tables(
    mode, deltas, texels_t, interp64, interp32, pivots64, pivots32, cof=None, prev=None
) -> Tables:
    """The kernel's tables of a chunk (see :func:`chain_kernel`); prev = (rig deltas, float32
    interpolated texels) at t − dt, or None. The float32 ones are the compiled decoder's. The
    kernel reads them joined (:func:`join`)."""
    nb = len(pivots32)
    gpu, gpu_n = linear_tables(mode, interp32[:, :nb], pivots32, normals=cof is not None)
    t = len(deltas)
    tables = (
        _matrices(deltas[..., :3, :]),
        _time_inner(affine_components(mode, texels_t, pivots64)),
        _time_inner(affine_components(mode, interp64, pivots64)),
        np.zeros((0, 9, t)) if cof is None else _matrices(cof),
        np.zeros((0, 12, t)) if prev is None else _matrices(prev[0][..., :3, :]),
        gpu,
        gpu_n,
        np.zeros((0, 12, t), np.float32)
        if prev is None
        else linear_tables(mode, prev[1][:, :nb], pivots32, False)[0],
    )
    return Tables(tables, t)


def join(chunks: list[Tables]) -> Group:
    """Chunks' tables (:func:`chain_tables`, one after the other in time) as one group, each table
    the chunks' concatenated along the times and padded with zeros to a multiple of
    :data:`WIDTH_STEP` (every column is its chunk's: a blend reads its own time alone)."""
    segments = np.cumsum([0] + [c.times for c in chunks])
    width = _width(int(segments[-1]))
    arrays = tuple(
        _padded(np.concatenate([c.arrays[i] for c in chunks], axis=-1), width)
        for i in range(len(chunks[0].arrays))
    )
    return Group(arrays, segments)


def _width(times: int) -> int:
    return -(-times // WIDTH_STEP) * WIDTH_STEP


def _padded(a: np.ndarray, width: int) -> np.ndarray:
    """a (..., T) → (..., width), contiguous, zeros past T."""
    out = np.zeros((*a.shape[:-1], width), a.dtype)
    out[..., : a.shape[-1]] = a
    return out


def chain_errors(
    mesh: MeshChain, group: Group, velocity_dt: float | None = None, curves: list | None = None
) -> list[ChunkErrors]:
    """verify's figures of one mesh over each chunk of a group (see
    :class:`bonevat.verify_blocks.ChunkErrors`), in one call of the kernel: tables from
    :func:`join`, velocity_dt with its previous time's tables, curves per chunk (rig at t, decoded
    at t, decoded at t − dt or None) of an extracted root motion, each (T, 3), or None.

    Each chunk's ChunkErrors holds its own rows of the errors, its own reductions and the group's
    step maxima (a maximum over the group is the maximum over its chunks')."""
    deltas, _, _, cof, prev_deltas, gpu, _, _ = group.arrays
    mesh.check(min(deltas.shape[0], gpu.shape[0]))
    width, v, t = deltas.shape[2], mesh.vertices, group.times
    segments = group.segments
    normals = mesh.normals and len(cof) > 0
    velocity = bool(velocity_dt) and len(prev_deltas) > 0
    err = mesh.buffer("err", (t, v))
    nerr = mesh.buffer("nerr", (t, v) if normals else (0, 0))
    verr = mesh.buffer("verr", (t, v) if velocity else (0, 0))
    step_sq = np.zeros((v, 5))
    frame_max = np.full(t, -np.inf)
    vertex_max = np.empty((len(segments) - 1, v))
    vertex_arg = np.empty((len(segments) - 1, v), np.int64)
    joined = None
    if curves is not None:
        joined = [
            None if c[0] is None else np.concatenate(c) for c in zip(*curves, strict=True)
        ]  # (rig, decoded, decoded at t − dt), each (T, 3) over the group
    rig, dec, dec_prev = joined if joined is not None else (None, None, None)
    chain_kernel(
        mesh.arrays,
        group.arrays,
        tuple(_padded(_curve(c, t), width) for c in (rig, dec, dec_prev)),
        (t, normals, velocity, curves is not None, float(velocity_dt or 1.0), SHARED, segments),
        (err, nerr, verr, step_sq, frame_max, vertex_max, vertex_arg),
    )
    steps = [float(m) ** 0.5 for m in step_sq.max(axis=0)] if v else [0.0] * 5
    outs = []
    for s, (a, b) in enumerate(pairwise(segments)):
        out = _Errors(err[a:b], steps, None, nerr[a:b] if normals else None, verr[a:b] if velocity else None)
        if v:
            out.reduced = (frame_max[a:b], vertex_max[s], vertex_arg[s])
        out.decode = (mesh, gpu, None if dec is None else dec[a:b], int(a))
        outs.append(out)
    return outs


class _Errors(ChunkErrors):
    """:class:`ChunkErrors` whose decoded positions are decoded when asked (verify reads them at one
    time per chunk at most): the compiled decoder at that time, moved by the decoded root curve."""

    decode: tuple

    def positions(self, k: int) -> np.ndarray:
        mesh, gpu, curve, first = self.decode
        mats = np.ascontiguousarray(gpu[..., first + k : first + k + 1])
        s5, _ = blend_tables(
            mesh.pos32, None, mesh.q_bones, mesh.q_w32, mats, np.zeros((len(mats), 9, 1), mats.dtype)
        )
        p = s5[0].astype(np.float64)
        return (p if curve is None else root_apply(curve[k], p)).astype(np.float32)
