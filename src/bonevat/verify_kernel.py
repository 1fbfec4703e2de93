"""verify's chain for lbs and matrix bakes as one compiled kernel (:func:`bonevat.jit.kernel`).

The states of :mod:`bonevat.verify` (S0 the rig's blend with the source's weights, S1 with the
top 4, S2, S3 and S4 the rig's deltas, the texels at t and the interpolated texels with the decoded
weights, all float64; S5 the float32 decoder) are linear in per-bone 3×4 matrices. Per vertex the
kernel blends each state's matrices over the vertex's influences, applies the blend to the vertex,
and reduces the states at once to verify's figures: the error |S5 − S0|, each step's largest
distance, the normals' angle and the velocity error, so no (T, V, 3) state is ever stored. Tables
hold the chunk's times as their innermost axis, so every loop over the times vectorises. One
thread: a parallel version (numba prange over blocks of 1,024 vertices) measured no faster on this
machine's 2 cores beside other work (a heldout-sized chunk, 61 times × 34,158 vertices: 0.77–1.40 s
against 0.91–1.09 s wall, load average 11).

S5 and its normals are the compiled decoder's operations on the compiled decoder's tables
(:func:`bonevat.decode.compiled.linear_tables`) in the same order: the decoder's result bit for bit.
The float64 states, like the decoder, skip influences of zero weight (they add an exact zero) and
blend before applying; they differ from the whole-mesh products (BLAS, another order of
the same float64 sums) within float64 rounding (tests/test_verify_chunks.py).
"""

from __future__ import annotations

import numpy as np

from bonevat.decode import affine_components, root_apply
from bonevat.decode.compiled import blend_tables, linear_tables
from bonevat.jit import kernel
from bonevat.verify_blocks import ChunkErrors


@kernel
def _nonzero(bones, weights, v, nzb, nzw):
    """The vertex v's influences of nonzero weight, left to right, into nzb and nzw; their count
    (an influence of zero weight adds an exact zero to a blend: it is skipped)."""
    n = 0
    for k in range(bones.shape[1]):
        w = weights[v, k]
        if w != w - w:
            nzb[n] = bones[v, k]
            nzw[n] = w
            n += 1
    return n


@kernel
def _blend(tab, nzb, nzw, n, acc):
    """acc (R, T) ← Σ_k nzw[k] tab[nzb[k]] over k < n, left to right from zeros, four or two
    influences per pass over acc (acc + w₀a₀ + w₁a₁ + … in that order: the sums of one at a time)."""
    acc[:] = acc.dtype.type(0)
    k = 0
    while k + 3 < n:
        a0, a1, a2, a3 = tab[nzb[k]], tab[nzb[k + 1]], tab[nzb[k + 2]], tab[nzb[k + 3]]
        w0, w1, w2, w3 = nzw[k], nzw[k + 1], nzw[k + 2], nzw[k + 3]
        for j in range(acc.shape[0]):
            for t in range(acc.shape[1]):
                acc[j, t] = (((acc[j, t] + w0 * a0[j, t]) + w1 * a1[j, t]) + w2 * a2[j, t]) + w3 * a3[j, t]
        k += 4
    while k + 1 < n:
        a0, a1 = tab[nzb[k]], tab[nzb[k + 1]]
        w0, w1 = nzw[k], nzw[k + 1]
        for j in range(acc.shape[0]):
            for t in range(acc.shape[1]):
                acc[j, t] = (acc[j, t] + w0 * a0[j, t]) + w1 * a1[j, t]
        k += 2
    if k < n:
        a0, w0 = tab[nzb[k]], nzw[k]
        for j in range(acc.shape[0]):
            for t in range(acc.shape[1]):
                acc[j, t] += w0 * a0[j, t]


@kernel
def _apply(acc, x, y, z, out):
    """out (3, T) ← the blended rows acc (12, T) applied to the point (x, y, z)."""
    for i in range(3):
        for t in range(acc.shape[1]):
            out[i, t] = acc[4 * i, t] * x + acc[4 * i + 1, t] * y + acc[4 * i + 2, t] * z + acc[4 * i + 3, t]


@kernel
def _decode(tab, nzb, nzw, n, x, y, z, acc, out):
    """out (3, T) float64 ← the compiled decoder's float32 position of a vertex at (x, y, z) with
    the influences nzb, nzw (nonzero, left to right), as bonevat.decode.compiled's _linear_kernel
    computes it: the same blend (_blend's sums), then the blend applied."""
    _blend(tab, nzb, nzw, n, acc)
    for t in range(acc.shape[1]):
        out[0, t] = acc[0, t] * x + acc[1, t] * y + acc[2, t] * z + acc[3, t]
        out[1, t] = acc[4, t] * x + acc[5, t] * y + acc[6, t] * z + acc[7, t]
        out[2, t] = acc[8, t] * x + acc[9, t] * y + acc[10, t] * z + acc[11, t]


@kernel
def _move(curve, p, translate):
    """p (3, T) ← p moved by each time's root motion, curve (4, T) rows cos yaw, sin yaw, x, z, with
    bonevat.decode.root_apply's operations."""
    for t in range(p.shape[1]):
        c, s = curve[0, t], curve[1, t]
        px, py, pz = p[0, t], p[1, t], p[2, t]
        p[0, t] = c * px + s * pz
        p[2, t] = -s * px + c * pz
        if translate:
            p[0, t] += curve[2, t]
            p[2, t] += curve[3, t]
        p[1, t] = py


@kernel
def _chain_range(
    first,
    last,
    pos64,
    nrm64,
    src_bones,
    src_w,
    top_bones,
    top_w,
    q_bones,
    q_w64,
    pos32,
    nrm32,
    q_w32,
    deltas,
    texels,
    interp,
    cof,
    prev_deltas,
    gpu,
    gpu_n,
    prev_gpu,
    rig_curve,
    gpu_curve,
    prev_curve,
    same_top,
    normals,
    velocity,
    roots,
    dt,
    err,
    nerr,
    verr,
    step_sq,
):
    """:func:`chain_kernel` for the vertices first..last."""
    times = deltas.shape[2]
    acc = np.empty((12, times))
    acc32 = np.empty((12, times), np.float32)
    acc9 = np.empty((9, times))
    acc32n = np.empty((9, times), np.float32)
    states = np.empty((6, 3, times))
    prev = np.empty((2, 3, times))
    n5 = np.empty((3, times))
    nref = np.empty((3, times))
    tiny32 = np.float32(1e-30)
    one32 = np.float32(1.0)
    src_b = np.empty(src_bones.shape[1], np.int64)
    src_nw = np.empty(src_bones.shape[1])
    top_b = np.empty(top_bones.shape[1], np.int64)
    top_nw = np.empty(top_bones.shape[1])
    q_b = np.empty(q_bones.shape[1], np.int64)
    q_nw64 = np.empty(q_bones.shape[1])
    q_b32 = np.empty(q_bones.shape[1], np.int64)
    q_nw32 = np.empty(q_bones.shape[1], np.float32)
    for v in range(first, last):
        x, y, z = pos64[v, 0], pos64[v, 1], pos64[v, 2]
        ns = _nonzero(src_bones, src_w, v, src_b, src_nw)
        nq = _nonzero(q_bones, q_w64, v, q_b, q_nw64)
        nq32 = _nonzero(q_bones, q_w32, v, q_b32, q_nw32)
        _blend(deltas, src_b, src_nw, ns, acc)
        _apply(acc, x, y, z, states[0])
        if same_top:
            states[1, :, :] = states[0]
        else:
            nt = _nonzero(top_bones, top_w, v, top_b, top_nw)
            _blend(deltas, top_b, top_nw, nt, acc)
            _apply(acc, x, y, z, states[1])
        _blend(deltas, q_b, q_nw64, nq, acc)
        _apply(acc, x, y, z, states[2])
        _blend(texels, q_b, q_nw64, nq, acc)
        _apply(acc, x, y, z, states[3])
        _blend(interp, q_b, q_nw64, nq, acc)
        _apply(acc, x, y, z, states[4])
        _decode(gpu, q_b32, q_nw32, nq32, pos32[v, 0], pos32[v, 1], pos32[v, 2], acc32, states[5])
        if roots:
            _move(rig_curve, states[4], True)
            _move(gpu_curve, states[5], True)
        for k in range(5):
            best = step_sq[v, k]
            for t in range(times):
                dx = states[k + 1, 0, t] - states[k, 0, t]
                dy = states[k + 1, 1, t] - states[k, 1, t]
                dz = states[k + 1, 2, t] - states[k, 2, t]
                best = max(best, dx * dx + dy * dy + dz * dz)
            step_sq[v, k] = best
        for t in range(times):
            dx = states[5, 0, t] - states[0, 0, t]
            dy = states[5, 1, t] - states[0, 1, t]
            dz = states[5, 2, t] - states[0, 2, t]
            err[t, v] = np.sqrt(dx * dx + dy * dy + dz * dz)
        if normals:
            nx, ny, nz = nrm32[v, 0], nrm32[v, 1], nrm32[v, 2]
            _blend(gpu_n, q_b32, q_nw32, nq32, acc32n)
            for t in range(times):
                ax = acc32n[0, t] * nx + acc32n[1, t] * ny + acc32n[2, t] * nz
                ay = acc32n[3, t] * nx + acc32n[4, t] * ny + acc32n[5, t] * nz
                az = acc32n[6, t] * nx + acc32n[7, t] * ny + acc32n[8, t] * nz
                inv = one32 / max(np.sqrt(ax * ax + ay * ay + az * az), tiny32)
                n5[0, t] = ax * inv
                n5[1, t] = ay * inv
                n5[2, t] = az * inv
            if roots:
                _move(gpu_curve, n5, False)
            _blend(cof, src_b, src_nw, ns, acc9)
            mx, my, mz = nrm64[v, 0], nrm64[v, 1], nrm64[v, 2]
            for i in range(3):
                for t in range(times):
                    nref[i, t] = acc9[3 * i, t] * mx + acc9[3 * i + 1, t] * my + acc9[3 * i + 2, t] * mz
            for t in range(times):
                ax, ay, az = n5[0, t], n5[1, t], n5[2, t]
                bx, by, bz = nref[0, t], nref[1, t], nref[2, t]
                na = max(np.sqrt(ax * ax + ay * ay + az * az), 1e-30)
                nb = max(np.sqrt(bx * bx + by * by + bz * bz), 1e-30)
                cosine = min(max((ax * bx + ay * by + az * bz) / (na * nb), -1.0), 1.0)
                nerr[t, v] = np.degrees(np.arccos(cosine))
        if velocity:
            _blend(prev_deltas, src_b, src_nw, ns, acc)
            _apply(acc, x, y, z, prev[0])
            _decode(prev_gpu, q_b32, q_nw32, nq32, pos32[v, 0], pos32[v, 1], pos32[v, 2], acc32, prev[1])
            if roots:
                _move(prev_curve, prev[1], True)
            for t in range(times):
                dx = (states[5, 0, t] - prev[1, 0, t]) - (states[0, 0, t] - prev[0, 0, t])
                dy = (states[5, 1, t] - prev[1, 1, t]) - (states[0, 1, t] - prev[0, 1, t])
                dz = (states[5, 2, t] - prev[1, 2, t]) - (states[0, 2, t] - prev[0, 2, t])
                verr[t, v] = np.sqrt(dx * dx + dy * dy + dz * dz) / dt


@kernel
def chain_kernel(
    pos64,
    nrm64,
    src_bones,
    src_w,
    top_bones,
    top_w,
    q_bones,
    q_w64,
    pos32,
    nrm32,
    q_w32,
    deltas,
    texels,
    interp,
    cof,
    prev_deltas,
    gpu,
    gpu_n,
    prev_gpu,
    rig_curve,
    gpu_curve,
    prev_curve,
    same_top,
    normals,
    velocity,
    roots,
    dt,
    err,
    nerr,
    verr,
    step_sq,
):
    """verify's figures of every vertex v at the chunk's T times: err[t, v] = |S5 − S0|, nerr[t, v]
    the angle in degrees between the decoded and the rig's normals (``normals``), verr[t, v] the
    velocity error (``velocity``), step_sq[v, k] the largest
    |S(k+1) − S(k)|² over the times. Tables (B, 12, T) float64 (cof (B, 9, T)), gpu / prev_gpu the
    decoder's (B, 12, T) float32 and gpu_n (B, 9, T); curves (4, T) (``roots``)."""
    _chain_range(
        0,
        pos64.shape[0],
        pos64,
        nrm64,
        src_bones,
        src_w,
        top_bones,
        top_w,
        q_bones,
        q_w64,
        pos32,
        nrm32,
        q_w32,
        deltas,
        texels,
        interp,
        cof,
        prev_deltas,
        gpu,
        gpu_n,
        prev_gpu,
        rig_curve,
        gpu_curve,
        prev_curve,
        same_top,
        normals,
        velocity,
        roots,
        dt,
        err,
        nerr,
        verr,
        step_sq,
    )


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
        self.same_top = mv.src_bones.shape == mv.top_bones.shape and (
            np.array_equal(mv.src_bones, mv.top_bones) and np.array_equal(mv.src_weights, mv.top_weights)
        )
        self.pos64, self.pos32 = c(mv.positions64, np.float64), c(mv.positions32, np.float32)
        self.nrm64 = c(mv.normals64, np.float64) if normals else np.zeros((0, 3))
        self.nrm32 = c(mv.normals32, np.float32) if normals else np.zeros((0, 3), np.float32)
        self.src_bones, self.src_w = c(mv.src_bones, np.int64), c(mv.src_weights, np.float64)
        self.top_bones, self.top_w = c(mv.top_bones, np.int64), c(mv.top_weights, np.float64)
        self.q_bones = c(mv.bones, np.int64)
        self.q_w64, self.q_w32 = c(mv.weights32, np.float64), c(mv.weights32, np.float32)

    def check(self, bones: int) -> None:
        for b in (self.src_bones, self.top_bones, self.q_bones):
            if b.size and (b.min() < 0 or b.max() >= bones):
                raise IndexError(f"bone indices must lie in [0, {bones})")


def chain_tables(
    mode, deltas, texels_t, interp64, interp32, pivots64, pivots32, cof=None, prev=None
) -> tuple:
    """The kernel's tables of a chunk (see :func:`chain_kernel`); prev = (rig deltas, float32
    interpolated texels) at t − dt, or None. The float32 ones are the compiled decoder's."""
    nb = len(pivots32)
    gpu, gpu_n = linear_tables(mode, interp32[:, :nb], pivots32, normals=cof is not None)
    t = len(deltas)
    return (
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


def chain_errors(
    mesh: MeshChain, tables: tuple, velocity_dt: float | None = None, curves=None
) -> ChunkErrors:
    """verify's figures of one mesh over a chunk (see :class:`bonevat.verify_blocks.ChunkErrors`):
    tables from :func:`chain_tables`, velocity_dt with its previous time's tables, curves (rig at t,
    decoded at t, decoded at t − dt or None) of an extracted root motion, each (T, 3)."""
    deltas, texels, interp, cof, prev_deltas, gpu, gpu_n, prev_gpu = tables
    mesh.check(min(deltas.shape[0], gpu.shape[0]))
    t, v = deltas.shape[2], mesh.vertices
    normals = mesh.normals and len(cof) > 0
    velocity = bool(velocity_dt) and len(prev_deltas) > 0
    err = np.empty((t, v))
    nerr = np.empty((t, v) if normals else (0, 0))
    verr = np.empty((t, v) if velocity else (0, 0))
    step_sq = np.zeros((v, 5))
    rig, dec, dec_prev = curves if curves is not None else (None, None, None)
    chain_kernel(
        mesh.pos64, mesh.nrm64, mesh.src_bones, mesh.src_w, mesh.top_bones, mesh.top_w,
        mesh.q_bones, mesh.q_w64, mesh.pos32, mesh.nrm32, mesh.q_w32,
        deltas, texels, interp, cof, prev_deltas, gpu, gpu_n, prev_gpu,
        _curve(rig, t), _curve(dec, t), _curve(dec_prev, t),
        mesh.same_top, normals, velocity, curves is not None, float(velocity_dt or 1.0),
        err, nerr, verr, step_sq,
    )  # fmt: skip
    steps = [float(m) ** 0.5 for m in step_sq.max(axis=0)] if v else [0.0] * 5
    out = _Errors(err, steps, None, nerr if normals else None, verr if velocity else None)
    out.decode = (mesh, gpu, dec)
    return out


class _Errors(ChunkErrors):
    """:class:`ChunkErrors` whose decoded positions are decoded when asked (verify reads them at one
    time per chunk at most): the compiled decoder at that time, moved by the decoded root curve."""

    decode: tuple

    def positions(self, k: int) -> np.ndarray:
        mesh, gpu, curve = self.decode
        mats = np.ascontiguousarray(gpu[..., k : k + 1])
        s5, _ = blend_tables(
            mesh.pos32, None, mesh.q_bones, mesh.q_w32, mats, np.zeros((len(mats), 9, 1), mats.dtype)
        )
        p = s5[0].astype(np.float64)
        return (p if curve is None else root_apply(curve[k], p)).astype(np.float32)
