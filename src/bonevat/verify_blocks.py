"""verify's chain for lbs and matrix bakes, a block of vertices at a time.

For these modes every state of the chain (see :mod:`bonevat.verify`) is linear in per-bone 3×4
matrices: S0 and S1 blend the rig's deltas with the source's and the top-4 weights, S2, S3 and S4
blend the deltas, the texels at t and the interpolated texels with the decoded weights (float64),
and S5 is the float32 decoder, what a GPU computes. Each state of a block of vertices is then one
product of the block's weight rows with the per-bone matrices of the chunk's times
(:func:`bonevat.decode.weight_rows`). Here a block goes through all six states, its distances and
its velocity pair while those products are still in cache, and only its (T, n) figures leave it:
the (T, V, 3) states of a whole mesh are never formed, which is most of what verify's time and
memory went to. The float32 state S5 is the compiled decoder's (:mod:`bonevat.decode.compiled`,
what ``SKINNERS`` calls): the same kernel on the same tables, so it is the decoder's result bit for
bit.

The products are laid out coordinate-major, (3, T, n): the tables' columns (coordinate then time,
the order :func:`bonevat.decode._affine_table` gives) times a block's transposed weight rows, so a
distance between two states runs over three contiguous (T, n) planes. The float64 states differ
from the whole-mesh products only in the order of float64 sums.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonevat.decode import (
    LINEAR_DENSITY_LIMIT,
    _affine_table,
    affine_components,
    vertex_blocks,
    weight_rows,
)
from bonevat.decode.compiled import blend_tables, linear_tables


def squared_distance(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """|a − b|² over an axis of length 3."""
    d = np.moveaxis(a - b, axis, 0)
    np.multiply(d, d, out=d)
    return d[0] + d[1] + d[2]


def distance(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """|a − b| over an axis of length 3 (np.linalg.norm's result, in fewer passes)."""
    return np.sqrt(squared_distance(a, b, axis))


def angle_deg(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """Angle in degrees between vectors over an axis of length 3 (zero vectors: 90°)."""
    (ax, ay, az), (bx, by, bz) = np.moveaxis(a, axis, 0), np.moveaxis(b, axis, 0)
    na = np.maximum(np.sqrt(ax * ax + ay * ay + az * az), 1e-30)
    nb = np.maximum(np.sqrt(bx * bx + by * by + bz * bz), 1e-30)
    return np.degrees(np.arccos(np.clip((ax * bx + ay * by + az * bz) / (na * nb), -1.0, 1.0)))


@dataclass
class _Rows:
    """One block's weight rows for one set of weights: the bones they use (sorted), (4U, n) rows
    for positions and, with normals, (3U, n) for normals, transposed; ``decoder`` keeps them as
    the float32 linear skinner does, (n, 4U) and (n, 3U), so that its products are the decoder's
    bit for bit."""

    used: np.ndarray
    x: np.ndarray
    xn: np.ndarray | None
    decoder: bool = False

    @classmethod
    def of(cls, positions, normals, bones, weights, dtype, decoder: bool = False) -> _Rows:
        used = np.unique(bones[weights != 0]).astype(np.int64)
        x = weight_rows(positions.astype(dtype), bones, weights, used)
        xn = None if normals is None else weight_rows(normals.astype(dtype), bones, weights, used, False)
        if not decoder:
            x, xn = np.ascontiguousarray(x.T), None if xn is None else np.ascontiguousarray(xn.T)
        return cls(used, x, xn, decoder)

    def apply(self, *tables: np.ndarray, normals: bool = False) -> list[np.ndarray]:
        """Each table (B, C, 3T) times the rows, in one product → [(3, T, n)]: coordinate-major, so
        that the distances between states run over contiguous (T, n) planes (``decoder``: views of
        the decoder's (n, 3T) product in that order)."""
        x = self.xn if normals else self.x
        k_dim, n = (x.shape[1], len(x)) if self.decoder else x.shape
        width = tables[0].shape[-1]
        if not len(self.used):
            return [np.zeros((3, width // 3, n), x.dtype) for _ in tables]
        cols = [t[self.used].reshape(k_dim, width) for t in tables]
        c = cols[0] if len(cols) == 1 else np.concatenate(cols, axis=1)
        if self.decoder:
            y = x @ c
            return [
                y[:, k * width : (k + 1) * width].reshape(n, 3, -1).transpose(1, 2, 0)
                for k in range(len(cols))
            ]
        y = c.T @ x
        return [y[k * width : (k + 1) * width].reshape(3, -1, n) for k in range(len(cols))]


@dataclass
class _Block:
    rows: np.ndarray
    src: _Rows  # the source's weights, float64 (normals: for the rig's normals)
    top: _Rows | None  # the strongest 4, renormalised; None when they are the source's own
    q64: _Rows  # the decoded weights, float64
    #: the decoder's inputs: float32 positions, normals (or None), bones (int64), float32 weights
    gpu: tuple


class MeshBlocks:
    """A mesh's vertices in blocks (those of the float32 linear skinner), with every weight set's
    rows built once for all the chunks verify measures. ``linear`` is False where the vertices
    share so few bones that the decoder hands them to its gathers (LINEAR_DENSITY_LIMIT): verify
    then measures them by the whole-mesh path."""

    def __init__(self, mv, normals: bool):
        self.vertices = len(mv.positions64)
        self.normals = normals
        parts = vertex_blocks(mv.bones, mv.weights32)
        dense = sum(len(r) * len(u) for r, u in parts) / max(mv.bones.size, 1)
        self.linear = dense <= LINEAR_DENSITY_LIMIT
        same = mv.src_bones.shape == mv.top_bones.shape and (
            np.array_equal(mv.src_bones, mv.top_bones) and np.array_equal(mv.src_weights, mv.top_weights)
        )
        n64 = mv.normals64 if normals else None
        n32 = mv.normals32 if normals else None
        w64 = mv.weights32.astype(np.float64)
        self.blocks: list[_Block] = []
        for rows, _ in parts if self.linear else []:
            p64, p32 = mv.positions64[rows], mv.positions32[rows]
            q_bones = mv.bones[rows]
            self.blocks.append(
                _Block(
                    rows,
                    _Rows.of(
                        p64,
                        None if n64 is None else n64[rows],
                        mv.src_bones[rows],
                        mv.src_weights[rows],
                        np.float64,
                    ),
                    None
                    if same
                    else _Rows.of(p64, None, mv.top_bones[rows], mv.top_weights[rows], np.float64),
                    _Rows.of(p64, None, q_bones, w64[rows], np.float64),
                    (
                        np.ascontiguousarray(p32, dtype=np.float32),
                        None if n32 is None else np.ascontiguousarray(n32[rows], dtype=np.float32),
                        np.ascontiguousarray(q_bones, dtype=np.int64),
                        np.ascontiguousarray(mv.weights32[rows], dtype=np.float32),
                    ),
                )
            )
        #: the vertex of each column of the figures chain_errors returns (its blocks in turn)
        self.order = np.concatenate([b.rows for b in self.blocks]) if self.blocks else np.zeros(0, np.int64)


@dataclass
class Tables:
    """A chunk's per-bone matrices as (B, C, 3T) tables: the rig's deltas, the texels at t and the
    interpolated texels (float64), the rig's normal matrices, and the previous time's rig; and the
    compiled decoder's tables (:func:`bonevat.decode.compiled.linear_tables`) of the interpolated
    stored texels and of the previous time's (velocity)."""

    deltas: np.ndarray
    texels: np.ndarray
    interp: np.ndarray
    gpu: tuple
    cof: np.ndarray | None
    prev_deltas: np.ndarray | None
    prev_gpu: tuple | None


def _components(m: np.ndarray) -> np.ndarray:
    """(T, B, R, C) matrices → (R, C, T, B)."""
    return np.moveaxis(m, (-2, -1), (0, 1))


def tables(mode, deltas, texels_t, interp64, interp32, pivots64, pivots32, cof=None, prev=None) -> Tables:
    """The chunk's tables (see :class:`Tables`); prev = (rig deltas, float32 interpolated texels)
    at t − dt, or None. The float32 decode is the compiled decoder's, in float32."""
    nb = len(pivots32)
    return Tables(
        _affine_table(_components(deltas[..., :3, :])),
        _affine_table(affine_components(mode, texels_t, pivots64)),
        _affine_table(affine_components(mode, interp64, pivots64)),
        linear_tables(mode, interp32[:, :nb], pivots32, normals=cof is not None),
        None if cof is None else _affine_table(_components(cof)),
        None if prev is None else _affine_table(_components(prev[0][..., :3, :])),
        None if prev is None else linear_tables(mode, prev[1][:, :nb], pivots32, normals=False),
    )


@dataclass
class ChunkErrors:
    """One mesh's figures over a chunk of times: the error (T, V), each step's largest distance,
    the decoded positions, the normal error in degrees and the velocity error (T, V), or None, and
    where a reference keeps them the rig's positions (T, V, 3).

    ``order``: the vertex of each column of err, nerr and verr when they come a block at a time
    (the blocks' vertices one after the other), and then gpu is (3, T, V) in that order; None:
    columns in vertex order and gpu (T, V, 3)."""

    err: np.ndarray
    step_max: list[float]
    gpu: np.ndarray
    nerr: np.ndarray | None
    verr: np.ndarray | None
    ref: np.ndarray | None = None
    order: np.ndarray | None = None

    def in_vertex_order(self, values: np.ndarray) -> np.ndarray:
        """(V,) values of the columns → the same in vertex order."""
        if self.order is None:
            return values.copy()
        out = np.empty_like(values)
        out[self.order] = values
        return out

    def positions(self, k: int) -> np.ndarray:
        """The decoded positions at the chunk's k-th time, (V, 3) float32 in vertex order."""
        if self.order is None:
            return self.gpu[k].astype(np.float32)
        out = np.empty((self.gpu.shape[2], 3), np.float32)
        out[self.order] = self.gpu[:, k].T
        return out


def _moved(curve: np.ndarray | None, planes: np.ndarray, translate: bool = True) -> np.ndarray:
    """(3, T, n) float64 planes moved by the root motion (x, z, yaw) of each time, curve (T, 3), with
    :func:`bonevat.decode.root_apply`'s operations (None: unmoved)."""
    if curve is None:
        return planes
    c = np.array([np.cos(m) for m in curve[:, 2]])[:, None]  # each time's, as root_apply takes it
    s = np.array([np.sin(m) for m in curve[:, 2]])[:, None]
    px, py, pz = planes
    out = np.stack([c * px + s * pz, py, -s * px + c * pz])
    if translate:
        out[0] += curve[:, :1]
        out[2] += curve[:, 1:2]
    return out


def chain_errors(
    mesh: MeshBlocks, tabs: Tables, velocity_dt: float | None = None, curves=None
) -> ChunkErrors:
    """The chain of :func:`bonevat.verify._chain` for lbs and matrix and the distances verify
    takes of it, a block at a time; velocity_dt (with the tables' previous time): the velocity
    error |(S5 − S5(t − dt)) − (S0 − S0(t − dt))| / dt as well. curves: a bake's extracted root
    motion, (T, 3) each: the rig's at t, which moves S4, the decoded one at t, which moves S5 and
    its normals, and the decoded one at t − dt (or None), which moves S5 there, as
    :meth:`bonevat.verify._RootMotion.add_back` moves the whole-mesh states."""
    rig_curve, gpu_curve, prev_curve = curves if curves is not None else (None, None, None)
    t = tabs.deltas.shape[-1] // 3
    v = mesh.vertices
    err = np.empty((t, v))
    gpu = np.empty((3, t, v), np.float32)
    normals = mesh.normals and tabs.cof is not None
    nerr = np.empty((t, v)) if normals else None
    verr = np.empty((t, v)) if velocity_dt else None
    step_max = np.full(5, -np.inf)
    start = 0
    for blk in mesh.blocks:
        at = slice(start, start + len(blk.rows))
        start = at.stop
        (s0,) = blk.src.apply(tabs.deltas)
        (s1,) = (s0,) if blk.top is None else blk.top.apply(tabs.deltas)
        s2, s3, s4 = blk.q64.apply(tabs.deltas, tabs.texels, tabs.interp)
        pos32, nrm32, bones, w32 = blk.gpu
        if bones.size and (bones.min() < 0 or bones.max() >= tabs.gpu[0].shape[0]):
            raise IndexError(f"bone indices must lie in [0, {tabs.gpu[0].shape[0]})")
        s5_32, n5 = blend_tables(pos32, nrm32 if normals else None, bones, w32, *tabs.gpu)  # (T, n, 3)
        s5 = _moved(gpu_curve, s5_32.transpose(2, 0, 1).astype(np.float64))
        gpu[..., at] = s5
        s4 = _moved(rig_curve, s4)
        states = (s0, s1, s2, s3, s4, s5)
        for k in range(5):  # the largest distance is the root of the largest square
            step_max[k] = max(step_max[k], float(squared_distance(states[k + 1], states[k], 0).max()) ** 0.5)
        err[:, at] = distance(s5, s0, axis=0)
        if normals:
            (nref,) = blk.src.apply(tabs.cof, normals=True)
            n5 = _moved(gpu_curve, n5.transpose(2, 0, 1).astype(np.float64), translate=False)
            nerr[:, at] = angle_deg(n5, nref, axis=0)
        if verr is not None:
            (s0p,) = blk.src.apply(tabs.prev_deltas)
            s5p = blend_tables(pos32, None, bones, w32, *tabs.prev_gpu)[0]
            moved = s5 - _moved(prev_curve, s5p.transpose(2, 0, 1).astype(np.float64))
            verr[:, at] = distance(moved, s0 - s0p, axis=0) / velocity_dt
    order = mesh.order
    return ChunkErrors(err, [float(s) for s in step_max], gpu, nerr, verr, order=order)
