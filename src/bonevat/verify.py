"""``bonevat verify``: how far the GPU result is from the rig, split into its causes.

The rig (reference) is the source skinned in float64 per the glTF spec, from the animation curves
themselves, at every sampled frame and at the midpoints between frames. The decoded result is what
the shaders compute from the bake's files alone. Between them lie five approximations, measured as
successive steps from the rig to the GPU, each step switching one more of them on:

1. ``influences``     keep the strongest 4 influences, renormalised
2. ``weights``        quantise the weights to UNORM8 (and with ``influences`` < 4, keep the strongest
                      2 or 1 of them, renormalised: the shaders' influence LOD)
3. ``transform_fit``  hold each delta as the mode's texels (translation + quaternion + uniform scale)
4. ``interpolation``  blend the texels of the neighbouring frames instead of evaluating at t
5. ``precision``      round the texels to the texture format and decode in float32

A step's figure is the distance between the results before and after it, per vertex.

Memory: the times are measured a chunk at a time (as many as :func:`bonevat.accuracy.frames_per_chunk`
allows for the largest mesh) and every figure is reduced as the chunks go (see
:mod:`bonevat.streaming`), so what verify holds grows with vertices + bones × frames. The one part
that grows with vertices × times is the exact 99th percentile's store of the largest 1% of the
samples (8 bytes each); ``--reference blender`` also keeps the reference positions at every frame,
since Blender's are compared with them at the end.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from fractions import Fraction
from functools import partial
from pathlib import Path

import numpy as np

from bonevat.accuracy import frames_per_chunk
from bonevat.anim.transforms import inverse_transpose
from bonevat.combine import combine
from bonevat.decode import (
    SKINNERS,
    affine_components,
    blend,
    blend_components,
    frame_position,
    frame_times,
    keep_influences,
    skin_matrices,
    skin_matrices_linear,
    unpack_influences,
)
from bonevat.encode.bones import ENCODERS
from bonevat.encode.skin import strongest_influences
from bonevat.errors import InputError
from bonevat.io.bake_reader import BakeFiles, read_bake
from bonevat.lod.authored import split_authored
from bonevat.output import source_path
from bonevat.sample import RIGID_MIN_BONE_FRAMES, frame_grid, sample_deltas, sample_hierarchy, sectioned_grid
from bonevat.streaming import SampleStats
from bonevat.verify_blocks import ChunkErrors, angle_deg, distance
from bonevat.verify_kernel import MeshChain, chain_errors, chain_tables, join

#: Vertex-times measured at once (the largest mesh's vertices × times per chunk) where whole-mesh
#: states are formed (dqs and vertex bakes, references kept for Blender or USD): a dozen or more
#: float64 (T, V, 3) arrays (the states, the decoded and previous positions, their differences),
#: ~400 bytes per vertex-time, so a chunk works in ~200–250 MiB whatever the clip length
#: (docs/memory-scaling.md).
VERIFY_BUDGET = 1 << 19
#: lbs and matrix bakes are measured by the compiled chain (verify_kernel), which holds ~24 bytes
#: per vertex-time (the error, normal and velocity figures): this many times VERIFY_BUDGET per chunk.
CHAIN_BUDGET_SCALE = 4
#: The chain's kernel measures this many chunks (each sampled and tabled alone, so with its own bits)
#: in one call: a vertex's fixed work per call (gathering its influences, the set-up of ~25 loops
#: over the times: about 2 µs) is spread over more times. A group's errors are held at once (err
#: and verr, 16 bytes per vertex-time: for the held-out character, 2 chunks of 61 times, +14 MiB of
#: peak; 4 chunks measured a little faster again, +83 MiB). Every figure is the same as chunk by
#: chunk (tests/test_verify_kernel.py); 1: one chunk per call.
CHAIN_GROUP_CHUNKS = 2

#: The rig's deltas of chunks that :func:`~bonevat.sample.sample_deltas` poses by the hierarchy (fewer
#: than RIGID_MIN_BONE_FRAMES bone-frames a chunk) are posed this many times at once
#: (:class:`_ChunkDeltas`): the same values (each time's are its own), in fewer numpy calls. 0: chunk by
#: chunk (tests).
SAMPLE_BLOCK_TIMES = 2048

SOURCES = ("influences", "weights", "transform_fit", "interpolation", "precision")
#: Default pass threshold on the largest error, relative to each mesh's diagonal. The p99 must meet
#: a quarter of it. Both at the sampled frames; midpoints are reported beside them.
DEFAULT_TOLERANCE = 2e-3
P99_SHARE = 0.25
WORST = 5
#: Motion vectors: the velocity (p(t) − p(t − dt)) / dt of the bake against the rig's at the sampled
#: frames, dt one frame at 60 Hz; its error is reported in mesh diagonals per second (informative).
VELOCITY_DT = 1.0 / 60.0


@dataclass
class MeshVertices:
    """A mesh's vertices in the chain's inputs. Arrays are (V, ·)."""

    name: str
    diagonal: float
    first: int  # index of the mesh's first vertex among every encoded vertex
    positions64: np.ndarray
    positions32: np.ndarray
    normals64: np.ndarray | None
    normals32: np.ndarray | None
    src_bones: np.ndarray
    src_weights: np.ndarray
    top_bones: np.ndarray
    top_weights: np.ndarray
    bones: np.ndarray
    weights32: np.ndarray


@dataclass
class Figures:
    """Error statistics of one mesh (or all) over a set of times."""

    max_error: float
    p99_error: float
    mean_error: float
    max_rel_error: float
    p99_rel_error: float
    mean_rel_error: float
    normal_max_deg: float
    normal_p99_deg: float
    normal_mean_deg: float
    sources: dict[str, float]
    #: velocity error, mesh diagonals per second (sampled frames only; see VELOCITY_DT)
    velocity_max_rel: float | None = None
    velocity_p99_rel: float | None = None
    #: the largest error and its 99th percentile relative to the character's (scene) diagonal, the
    #: rest-pose bounding box of every mesh together (None when the bake does not record it)
    max_scene_rel: float | None = None
    p99_scene_rel: float | None = None

    def to_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items()}


@dataclass
class MeshReport:
    name: str
    diagonal: float
    frames: Figures
    midpoints: Figures | None
    worst: list[dict]
    per_frame_rel: np.ndarray  # (F,) worst relative error at each sampled frame
    per_vertex_rel: np.ndarray  # (V,) each vertex's worst relative error over the sampled frames
    worst_time: float  # seconds from the clip start of the frame with the largest error
    errors_at_worst: np.ndarray  # (V,) errors at that frame
    positions_at_worst: np.ndarray  # (V, 3) decoded positions at that frame


@dataclass
class ClipReport:
    name: str
    frames: int
    meshes: list[MeshReport]
    #: the clip's frame rate and how the bake chose it (bonevat.json ``clips[].sampling``)
    rate: float = 0.0
    sampling: dict | None = None

    def combined(self, which: str) -> dict:
        figs = [getattr(m, which) for m in self.meshes if getattr(m, which) is not None]
        if not figs:
            return {}
        return {
            "max_rel_error": max(f.max_rel_error for f in figs),
            "p99_rel_error": max(f.p99_rel_error for f in figs),
            "mean_rel_error": float(np.mean([f.mean_rel_error for f in figs])),
            "max_error": max(f.max_error for f in figs),
            "normal_max_deg": max(f.normal_max_deg for f in figs),
            "sources": {s: max(f.sources[s] for f in figs) for s in SOURCES},
            **_velocity(figs),
            **_scene(figs),
        }


@dataclass
class VerifyReport:
    folder: str
    source: str
    tolerance: float
    clips: list[ClipReport] = field(default_factory=list)
    blender: dict | None = None
    mode: str = "lbs"
    #: the rig checked against UsdSkel's own skinning (``reference="usd"``)
    usd: dict | None = None
    #: cross-fade figures (``crossfade=True``, :mod:`bonevat.verify_crossfade`); reported, not judged
    crossfade: dict | None = None
    #: influences per vertex the figures skin with (the shaders' BV_INFLUENCES)
    influences: int = 4
    #: the character's (scene) rest-pose diagonal as the bake recorded it, scene units
    scene_diagonal: float | None = None
    #: the mesh LODs measured anew from their files (:func:`bonevat.verify_lods.lod_report`), or
    #: None for a bake without mesh LODs
    mesh_lods: dict | None = None

    def overall(self, which: str = "frames") -> dict:
        parts = [c.combined(which) for c in self.clips]
        parts = [p for p in parts if p]
        if not parts:
            return {"max_rel_error": 0.0, "p99_rel_error": 0.0}
        out = {
            "max_rel_error": max(p["max_rel_error"] for p in parts),
            "p99_rel_error": max(p["p99_rel_error"] for p in parts),
            "sources": {s: max(p["sources"][s] for p in parts) for s in SOURCES},
        }
        if all("max_scene_rel" in p for p in parts):
            out["max_scene_rel"] = max(p["max_scene_rel"] for p in parts)
            out["p99_scene_rel"] = max(p["p99_scene_rel"] for p in parts)
        return out

    @property
    def passed(self) -> bool:
        o = self.overall()
        ok = o["max_rel_error"] <= self.tolerance and o["p99_rel_error"] <= self.tolerance * P99_SHARE
        ok = ok and (self.usd is None or self.usd["pass"])
        ok = ok and (self.mesh_lods is None or self.mesh_lods["pass"])
        return ok and (self.blender is None or self.blender["pass"])

    def to_dict(self) -> dict:
        o = self.overall()
        return {
            "pass": self.passed,
            "mode": self.mode,
            "influences": self.influences,
            "tolerance": self.tolerance,
            "p99_tolerance": self.tolerance * P99_SHARE,
            "scene_diagonal": self.scene_diagonal,
            "folder": self.folder,
            "source": self.source,
            "max_rel_error": o["max_rel_error"],
            "p99_rel_error": o["p99_rel_error"],
            "sources": o.get("sources", {}),
            "midpoints": self.overall("midpoints"),
            "velocity": {
                "dt": VELOCITY_DT,
                "unit": "mesh diagonals per second",
                **_velocity([m.frames for c in self.clips for m in c.meshes]),
            },
            "blender": self.blender,
            "usd": self.usd,
            **({"crossfade": self.crossfade} if self.crossfade is not None else {}),
            **({"mesh_lods": self.mesh_lods} if self.mesh_lods is not None else {}),
            "clips": [
                {
                    "name": c.name,
                    "frames": c.frames,
                    "rate": c.rate,
                    "sampling": c.sampling,
                    **c.combined("frames"),
                    "midpoints": c.combined("midpoints"),
                    "meshes": [
                        {
                            "name": m.name,
                            "diagonal": m.diagonal,
                            **m.frames.to_dict(),
                            "midpoints": m.midpoints.to_dict() if m.midpoints else None,
                            "worst": m.worst,
                        }
                        for m in c.meshes
                    ],
                }
                for c in self.clips
            ],
        }


def _scene(figs) -> dict:
    """The largest figures of ``figs`` relative to the character's diagonal: {max_scene_rel,
    p99_scene_rel} or {} when not recorded."""
    figs = [f for f in figs if f.max_scene_rel is not None]
    if not figs:
        return {}
    return {
        "max_scene_rel": max(f.max_scene_rel for f in figs),
        "p99_scene_rel": max(f.p99_scene_rel for f in figs),
    }


def _velocity(figs) -> dict:
    """The largest velocity figures of ``figs``: {velocity_max_rel, velocity_p99_rel} or {}."""
    figs = [f for f in figs if f.velocity_max_rel is not None]
    if not figs:
        return {}
    return {
        "velocity_max_rel": max(f.velocity_max_rel for f in figs),
        "velocity_p99_rel": max(f.velocity_p99_rel for f in figs),
    }


def _normal_matrices(deltas: np.ndarray) -> np.ndarray:
    """(T, B, 3, 3) inverse transpose of each delta's linear part, what normals are skinned by."""
    return inverse_transpose(deltas[..., :3, :3])


def _reference_normals(normals: np.ndarray, bones, weights, cof: np.ndarray) -> np.ndarray:
    """Normals skinned by the blend of the influences' ``cof`` (see :func:`_normal_matrices`): (T, V, 3)."""
    m = np.sum(weights[:, :, None, None] * cof[:, bones], axis=-3)  # (T, V, 3, 3)
    return np.einsum("tvij,vj->tvi", m, normals)


class _ChunkDeltas:
    """sample_deltas(character, clip, times[t0 : t0 + chunk]) for each chunk's t0, in order: where
    each chunk would be posed by the hierarchy, a block of chunks is posed at once
    (:func:`~bonevat.sample.sample_hierarchy`, :data:`SAMPLE_BLOCK_TIMES`) and sliced."""

    def __init__(self, character, clip, times: np.ndarray, chunk: int):
        self.character, self.clip, self.times, self.chunk = character, clip, times, chunk
        per_chunk = character.skeleton.count * min(chunk, len(times))
        self.block = 0
        if SAMPLE_BLOCK_TIMES and per_chunk < RIGID_MIN_BONE_FRAMES:
            self.block = chunk * max(1, SAMPLE_BLOCK_TIMES // chunk)
        self._start, self._deltas = -1, None

    def __call__(self, t0: int) -> np.ndarray:
        if not self.block:
            return sample_deltas(self.character, self.clip, self.times[t0 : t0 + self.chunk])
        start = t0 - t0 % self.block
        if start != self._start:
            self._start = start
            self._deltas = sample_hierarchy(self.character, self.clip, self.times[start : start + self.block])
        return self._deltas[t0 - start : t0 - start + self.chunk]


class _MeshStream:
    """One mesh's errors over a set of times, reduced chunk by chunk.

    Keeps what the report reads: the statistics of every (vertex, time) sample (max, mean, exact
    p99; relative ones are these over the diagonal), each step's maximum, each time's worst error
    (T,), each vertex's worst error and the first time it occurs (V,), and the errors and decoded
    positions at the first time with the largest error (V,), (V, 3).
    """

    def __init__(self, times: np.ndarray, vertices: int, diag: float, normals: bool, keep_reference: bool):
        self.times = times
        self.diag = diag
        self.err = SampleStats(len(times) * vertices, divisor=max(diag, 1e-30))
        self.nerr = SampleStats(len(times) * vertices) if normals else None
        self.steps = dict.fromkeys(SOURCES, -np.inf)
        self.per_frame: list[np.ndarray] = []
        self.per_vertex = np.full(vertices, -np.inf)
        self.vertex_time = np.zeros(vertices, dtype=np.int64)
        self.worst = -np.inf
        self.worst_index = 0
        self.errors_at_worst = np.zeros(vertices)
        self.positions_at_worst = np.zeros((vertices, 3), dtype=np.float32)
        self.reference: list[np.ndarray] | None = [] if keep_reference else None
        self.verr: SampleStats | None = None  # velocity errors, at the sampled frames only

    def add(self, first: int, out: ChunkErrors) -> None:
        """The figures of times first.. first + T (see :class:`ChunkErrors`)."""
        err = out.err
        self.err.add(err, None if out.reduced is None else float(np.max(out.reduced[0])))
        if self.nerr is not None:
            self.nerr.add(out.nerr)
        if out.verr is not None:
            if self.verr is None:
                self.verr = SampleStats(  # its max and p99 are reported, not its mean
                    len(self.times) * len(self.per_vertex), divisor=max(self.diag, 1e-30), means=False
                )
            self.verr.add(out.verr)
        for s, d in zip(SOURCES, out.step_max, strict=True):
            self.steps[s] = max(self.steps[s], d)
        if out.reduced is not None:
            frame_max, vertex_max, vertex_arg = out.reduced
        else:
            frame_max = err.max(axis=1)
            vertex_max = out.in_vertex_order(err.max(axis=0))
            vertex_arg = out.in_vertex_order(np.argmax(err, axis=0))
        self.per_frame.append(frame_max)
        k = int(np.argmax(frame_max))
        if frame_max[k] > self.worst:  # strictly: the first time with the largest error, as argmax
            self.worst, self.worst_index = float(frame_max[k]), first + k
            self.errors_at_worst = out.in_vertex_order(err[k])
            self.positions_at_worst = out.positions(k)
        later = vertex_max > self.per_vertex
        self.per_vertex[later] = vertex_max[later]
        self.vertex_time[later] = first + vertex_arg[later]
        if self.reference is not None:
            self.reference.append(out.ref)

    def figures(self, scene_diagonal: float | None = None) -> Figures:
        """The figures; with the character's diagonal also max and p99 relative to it."""
        e, n = self.err, self.nerr
        scene = None if not scene_diagonal else float(scene_diagonal)
        return Figures(
            max_error=e.maximum(),
            p99_error=e.percentile(),
            mean_error=e.mean(),
            max_rel_error=e.maximum(scaled=True),
            p99_rel_error=e.percentile(scaled=True),
            mean_rel_error=e.mean(scaled=True),
            normal_max_deg=n.maximum() if n else 0.0,
            normal_p99_deg=n.percentile() if n else 0.0,
            normal_mean_deg=n.mean() if n else 0.0,
            sources={s: self.steps[s] / max(self.diag, 1e-30) for s in SOURCES},
            velocity_max_rel=self.verr.maximum(scaled=True) if self.verr else None,
            velocity_p99_rel=self.verr.percentile(scaled=True) if self.verr else None,
            max_scene_rel=None if scene is None else e.maximum() / scene,
            p99_scene_rel=None if scene is None else e.percentile() / scene,
        )


def _chain(
    mode, mv: MeshVertices, deltas, texels_t, texels_interp64, texels_interp32, pivots64, pivots32, cof=None
):
    """Positions of the six states S0..S5 for times (T, ...) → list of (T, V, 3), the decoded
    normals, and (with ``cof``, see :func:`_normal_matrices`) the reference normals (T, V, 3).

    The float64 states are products of per-bone matrices (:func:`bonevat.decode.skin_matrices_linear`
    and the linear skinners): the reference blend Σ w D and the modes' skins evaluated in another
    order than the per-vertex specification, equal to it within float64 rounding; S5 is the float32
    decoder, what a GPU computes."""
    skin = SKINNERS[mode]
    if mode == "vertex":  # the rig's own result, per vertex: no influence or weight step
        # the reference as the bake's vertex encoder computes it (the same function, the same bits)
        s0 = skin_matrices(mv.positions64, mv.src_bones, mv.src_weights, deltas)
        nref = None if cof is None else _reference_normals(mv.normals64, mv.src_bones, mv.src_weights, cof)
        v = slice(mv.first, mv.first + len(mv.positions64))
        texels_t, texels_interp64, texels_interp32 = (
            t[..., v, :, :] for t in (texels_t, texels_interp64, texels_interp32)
        )
        s3, _ = skin(mv.positions64, None, None, None, texels_t)
        s4, _ = skin(mv.positions64, None, None, None, texels_interp64)
        s5, n5 = skin(mv.positions32, mv.normals32, None, None, texels_interp32)
        return [s0, s0, s0, s3, s4, s5.astype(np.float64)], n5, nref
    s0, nref = skin_matrices_linear(
        mv.positions64, mv.src_bones, mv.src_weights, deltas, None if cof is None else mv.normals64, cof
    )
    # a skin of at most 4 influences whose weights sum to 1 keeps them all: the same inputs, so
    # the same result, bit for bit
    same = mv.src_bones.shape == mv.top_bones.shape and (
        np.array_equal(mv.src_bones, mv.top_bones) and np.array_equal(mv.src_weights, mv.top_weights)
    )
    s1 = s0 if same else skin_matrices_linear(mv.positions64, mv.top_bones, mv.top_weights, deltas)[0]
    w64 = mv.weights32.astype(np.float64)
    if mode in ("lbs", "matrix"):  # S2, S3 and S4 blend the same weights: one product for the three
        mats = [
            np.moveaxis(deltas[..., :3, :], (-2, -1), (0, 1)),
            affine_components(mode, texels_t, pivots64),
            affine_components(mode, texels_interp64, pivots64),
        ]
        (s2, s3, s4), _ = blend_components(mv.positions64, mv.bones, w64, mats)
    else:
        s2 = skin_matrices_linear(mv.positions64, mv.bones, w64, deltas)[0]
        s3, _ = skin(mv.positions64, None, mv.bones, w64, texels_t, pivots64)
        s4, _ = skin(mv.positions64, None, mv.bones, w64, texels_interp64, pivots64)
    s5, n5 = skin(mv.positions32, mv.normals32, mv.bones, mv.weights32, texels_interp32, pivots32)
    return [s0, s1, s2, s3, s4, s5.astype(np.float64)], n5, nref


def _previous_pair(mode, mv: MeshVertices, deltas, texels_t, texels_interp32, pivots64, pivots32):
    """The two states of :func:`_chain` that the velocity figure reads, (T, V, 3) each: the decoded
    positions (S5) and the reference (the rig S0; for dqs S3, dual quaternion skinning of the rig)."""
    skin = SKINNERS[mode]
    if mode == "vertex":
        v = slice(mv.first, mv.first + len(mv.positions64))
        s5, _ = skin(mv.positions32, None, None, None, texels_interp32[..., v, :, :])
    else:
        s5, _ = skin(mv.positions32, None, mv.bones, mv.weights32, texels_interp32, pivots32)
    if mode == "dqs":
        ref, _ = skin(mv.positions64, None, mv.bones, mv.weights32.astype(np.float64), texels_t, pivots64)
    else:
        ref = skin_matrices_linear(mv.positions64, mv.src_bones, mv.src_weights, deltas)[0]
    return s5.astype(np.float64), ref


def _whole_mesh(mode, mv: MeshVertices, chunk, cof, prev, move, move_prev) -> ChunkErrors:
    """One mesh's figures over a chunk of times from its whole (T, V, 3) states (:func:`_chain`):
    the path of dqs, vertex, root motion and references kept for Blender or USD. chunk = (deltas,
    texels at t, interpolated texels float64 and float32, pivots float64 and float32); prev: the
    velocity's (deltas, dqs texels, float32 interpolated texels) at t − dt, or None; move, move_prev:
    the root motion's add_back at the chunk's times and at t − dt, or None."""
    deltas, texels_t, interp64, interp32, pivots64, pivots32 = chunk
    states, n5, nref = _chain(mode, mv, deltas, texels_t, interp64, interp32, pivots64, pivots32, cof)
    if move is not None:
        states[4], states[5], n5 = move(states[4], states[5], n5)
    if mode == "dqs":
        # parity with dual quaternion skinning of the rig: the DQS-vs-LBS deviation
        # (step 3, "bulging") is reported as transform_fit but not held against it
        err = distance(states[5], states[3]) + distance(states[2], states[0])
    else:
        err = distance(states[5], states[0])
    steps = [float(distance(states[k + 1], states[k]).max()) for k in range(len(SOURCES))]
    nerr = None if cof is None else angle_deg(n5.astype(np.float64), nref)
    verr = None
    if prev is not None:
        bake_p, ref_p = _previous_pair(mode, mv, *prev, pivots64, pivots32)
        if move_prev is not None:  # the decoded skin at t − dt moved by its root motion too
            bake_p = move_prev(bake_p, bake_p, None)[1]
        ref = 3 if mode == "dqs" else 0  # dqs: against dual quaternion skinning of the rig
        verr = distance(states[5] - bake_p, states[ref] - ref_p) / VELOCITY_DT
    return ChunkErrors(err, steps, states[5], nerr, verr, states[0])


def _mesh_vertices(files: BakeFiles, character, influences: int = 4) -> list[MeshVertices]:
    items = files.meta["meshes"]["items"]
    layout = files.meta["meshes"]["influences"]["layout"]
    if [m.name for m in character.meshes] != [i["name"] for i in items]:
        raise InputError(files.folder, "its meshes do not match the source's (was the source re-exported?)")
    out, first = [], 0
    for bound, item, (_, prims) in zip(character.meshes, items, files.meshes, strict=True):
        if len(prims) != len(bound.primitives):
            raise InputError(
                files.folder, f"mesh '{bound.name}' has a different primitive count than the source"
            )
        cols = {k: [] for k in MeshVertices.__dataclass_fields__ if k not in ("name", "diagonal", "first")}
        width = max(bp.bones.shape[1] for bp in bound.primitives)
        for bp, ev in zip(bound.primitives, prims, strict=True):
            if len(ev.positions) != len(bp.positions):
                raise InputError(
                    files.folder, f"mesh '{bound.name}' has a different vertex count than the source"
                )
            pad = width - bp.bones.shape[1]
            tb, tw, _ = strongest_influences(bp.bones, bp.weights)
            b, w = keep_influences(*unpack_influences(ev.color, ev.uv1, ev.uv2, layout), influences)
            nrm = bp.normals if bp.normals is not None else np.zeros_like(bp.positions)
            cols["positions64"].append(bp.positions)
            cols["positions32"].append(ev.positions)
            cols["normals64"].append(nrm)
            cols["normals32"].append(ev.normals if ev.normals is not None else nrm.astype(np.float32))
            cols["src_bones"].append(np.pad(bp.bones, ((0, 0), (0, pad))))
            cols["src_weights"].append(np.pad(bp.weights, ((0, 0), (0, pad))))
            cols["top_bones"].append(tb)
            cols["top_weights"].append(tw)
            cols["bones"].append(b)
            cols["weights32"].append(w)
        arrays = {k: np.concatenate(v) for k, v in cols.items()}
        out.append(MeshVertices(bound.name, item["diagonal"], first, **arrays))
        first += bound.vertex_count
    return out


def _chain_group(pending: list, blocks: list[MeshChain], streams: list, frames: bool, roots: bool) -> None:
    """The compiled chain's meshes over pending chunks [(first time, tables, root curves)], in one
    kernel call per mesh (:func:`bonevat.verify_kernel.join`), each chunk's figures added to the
    mesh's stream in time order as if measured alone."""
    group = join([p[1] for p in pending])
    curves = [p[2] for p in pending] if roots else None
    for mi, block in enumerate(blocks):
        if not block.linear:
            continue
        outs = chain_errors(block, group, VELOCITY_DT if frames else None, curves)
        for (t0, _, _), out in zip(pending, outs, strict=True):
            streams[mi].add(t0, out)


def _grid(clip, rows, cm: dict):
    """The frames the bake sampled ``clip`` at, from its metadata: even at its rate, or in the
    sections it lists (:func:`bonevat.sample.sectioned_grid`)."""
    sec = cm.get("sections")
    if sec is None:
        return frame_grid(clip, rows.rate) if rows.rate > 0 else frame_grid(clip, 1.0)
    k, first, m = rows.sections[-1]
    intervals = k + (rows.frames - 1 - first) // m
    key_rate = Fraction(*sec["key_rate_fraction"])
    return sectioned_grid(clip, key_rate, intervals, [(k, m) for k, _, m in rows.sections])


def verify(
    folder: str | Path,
    source: str | Path | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
    midpoints: bool = True,
    budget: int = VERIFY_BUDGET,
    reference: str = "spec",
    crossfade: bool = False,
    influences: int = 4,
) -> VerifyReport:
    """Measure a bake against its source rig. Raises InputError for unreadable or mismatched input.

    budget : vertex-times skinned at once (the largest mesh's vertices × times per chunk, at least
    one time per chunk); it bounds the working memory and changes no figure.

    reference : "spec" (bonevat's float64 glTF evaluation) or "blender", which also checks that
    reference against Blender's importer and armature deformation at every sampled frame where the
    two define the curves alike (see :mod:`bonevat.reference.blender`); "usd" checks it against
    UsdSkel's own skinning of a USD source at every sampled frame (:mod:`bonevat.reference.usd`).

    crossfade : also measure cross-fades between every pair of clips (:mod:`bonevat.verify_crossfade`).
    influences : 4, 2 or 1: the figures of the shaders built with that ``BV_INFLUENCES`` (the LOD's
    departure lands in the ``weights`` step).
    """
    if reference not in ("spec", "blender", "usd"):
        raise InputError("--reference", f"unknown reference '{reference}'", "use spec, blender or usd")
    files = read_bake(folder)
    meta = files.meta
    mode = meta["mode"]
    recorded = meta.get("sources") or [meta["source"]]
    paths = [source_path(folder, r) for r in recorded]
    if source is not None:
        paths[0] = Path(source)
    for i, (path, record) in enumerate(zip(paths, recorded, strict=True)):
        if i == 0 and source is not None:
            continue
        if not path.exists() or hashlib.sha256(path.read_bytes()).hexdigest() != record["sha256"]:
            what = "is missing" if not path.exists() else "has changed since the bake (sha256 differs)"
            raise InputError(path, what, "re-bake, or pass --source")
    src = paths[0]
    character = combine(paths, rebind=meta.get("rebind", False))
    character, _ = split_authored(character, single_source=len(paths) == 1)  # LOD 0, as baked
    if mode == "vertex":
        from bonevat.bake import rig_vertices  # the bake's modules, needed by vertex bakes alone

        encode = rig_vertices(character).encoder()
    else:
        encode = ENCODERS[mode]
    scene = character.scene
    if character.skeleton.names != [b["name"] for b in meta["bones"]]:
        raise InputError(src, "has a different skeleton than the bake")
    if influences not in (4, 2, 1):
        raise InputError("--influences", f"{influences} influences", "use 4, 2 or 1")
    meshes = _mesh_vertices(files, character, influences)
    tex = files.texture
    pivots32 = tex.pivots if mode == "vertex" else tex.pivots[: character.skeleton.count]  # no root slot
    pivots64 = pivots32.astype(np.float64)
    has_normals = [mv.normals64 is not None and bool(np.any(mv.normals64)) for mv in meshes]
    linear = mode in ("lbs", "matrix")  # measured by the compiled chain (verify_kernel)
    blocks = [MeshChain(mv, has_normals[mi]) for mi, mv in enumerate(meshes)] if linear else []
    scale = CHAIN_BUDGET_SCALE if linear and reference == "spec" else 1  # the chain holds no states
    chunk = frames_per_chunk(max((len(mv.positions64) for mv in meshes), default=1), budget * scale)
    scene_diag = (meta.get("accuracy") or {}).get("diagonal")
    report = VerifyReport(
        str(folder), str(src), tolerance, mode=mode, influences=influences, scene_diagonal=scene_diag
    )
    by_name = {c.name: c for c in scene.clips}
    spec_frames: list = []
    extracted = (meta.get("root_motion") or {}).get("mode") == "extract"
    for ci, cm in enumerate(meta["clips"]):
        clip = by_name.get(cm["name"])
        if clip is None:
            raise InputError(src, f"has no clip '{cm['name']}' any more")
        rows = tex.clips[ci]
        # texels of the frames, unrounded, re-encoded from the rig exactly as the bake did
        grid = _grid(clip, rows, cm)
        if grid.count != rows.frames:
            raise InputError(
                folder, f"clip '{clip.name}' has {rows.frames} frames; the source gives {grid.count}"
            )
        frame_deltas = sample_deltas(character, clip, grid.times)
        roots = _RootMotion(meta, ci, character, frame_deltas) if extracted else None
        frame_texels64, _ = encode(roots.in_place if roots else frame_deltas, pivots64)
        frame_texels32 = tex.frames_texels(ci, np.arange(rows.frames))
        t_frames = frame_times(rows)
        # the frames are measured where the bake sampled them: a STEP jump's held frame just before it
        t_sampled = np.clip(grid.times - clip.start, 0.0, clip.duration) if grid.held else t_frames
        intervals = np.ones(max(rows.frames - 1, 0), dtype=bool)
        intervals[list(grid.held)] = False  # a held jump's pair: no time plays between them
        t_mid = 0.5 * (t_frames[:-1] + t_frames[1:])[intervals] if midpoints else np.zeros(0)
        results: dict[str, list[_MeshStream]] = {}
        for label, times in (("frames", t_sampled), ("midpoints", t_mid)):
            if not len(times):
                continue
            keep_ref = label == "frames" and reference in ("blender", "usd")
            streams = [
                _MeshStream(times, len(mv.positions64), mv.diagonal, has_normals[mi], keep_ref)
                for mi, mv in enumerate(meshes)
            ]
            pending: list = []  # chunks whose chain is measured together (_chain_group)
            rig_at = _ChunkDeltas(character, clip, clip.start + np.minimum(times, clip.duration), chunk)
            rig_before = _ChunkDeltas(  # at t − dt (clamped to the clip, as verify plays)
                character, clip, clip.start + np.clip(times - VELOCITY_DT, 0.0, clip.duration), chunk
            )
            for t0 in range(0, len(times), chunk):
                tt = times[t0 : t0 + chunk]
                deltas = rig_at(t0)
                texels_t, _ = encode(deltas, pivots64)
                a, b, u = frame_position(rows, tt, loop=False)
                interp64 = blend(mode, frame_texels64[a], frame_texels64[b], u[:, None, None, None])
                interp32 = blend(
                    mode, frame_texels32[a], frame_texels32[b], u[:, None, None, None].astype(np.float32)
                )
                cof = _normal_matrices(deltas) if any(has_normals) else None
                if label == "frames":  # the bake and the rig at t − dt (clamped to the clip, as verify plays)
                    tp = np.clip(tt - VELOCITY_DT, 0.0, clip.duration)
                    deltas_p = rig_before(t0)
                    pa, pb, pu = frame_position(rows, tp, loop=False)
                    prev_args = (
                        deltas_p,
                        encode(deltas_p, pivots64)[0] if mode == "dqs" else None,
                        blend(
                            mode,
                            frame_texels32[pa],
                            frame_texels32[pb],
                            pu[:, None, None, None].astype(np.float32),
                        ),
                    )
                fused = linear and not keep_ref
                curves = None
                if fused and roots:  # the root motion at t (rig and decoded) and the decoded at t − dt
                    curves = (
                        roots.rig_curve(a, b, u),
                        roots.decoded_curve(tex, frame_texels32, tt),
                        roots.decoded_curve(tex, frame_texels32, tp) if label == "frames" else None,
                    )
                if fused and any(blocks[mi].linear for mi in range(len(meshes))):
                    pending.append(
                        (
                            t0,
                            chain_tables(
                                mode,
                                deltas,
                                texels_t,
                                interp64,
                                interp32,
                                pivots64,
                                pivots32,
                                cof,
                                (prev_args[0], prev_args[2]) if label == "frames" else None,
                            ),
                            curves,
                        )
                    )
                    if len(pending) >= CHAIN_GROUP_CHUNKS or t0 + chunk >= len(times):
                        _chain_group(pending, blocks, streams, label == "frames", roots is not None)
                        pending = []
                for mi, mv in enumerate(meshes):
                    if fused and blocks[mi].linear:
                        continue
                    move = move_prev = None
                    if roots:  # the in-place skins moved by the root motion, as an engine does
                        move = partial(roots.add_back, tex, tt, a, b, u)
                        move_prev = partial(roots.add_back, tex, tp, pa, pb, pu)
                    out = _whole_mesh(
                        mode,
                        mv,
                        (deltas, texels_t, interp64, interp32, pivots64, pivots32),
                        cof if has_normals[mi] else None,
                        prev_args if label == "frames" else None,
                        move,
                        move_prev,
                    )
                    streams[mi].add(t0, out)
            for block in blocks:
                block.release()
            results[label] = streams
        mesh_reports = []
        for mi, mv in enumerate(meshes):
            fr = results["frames"][mi]
            mid = results["midpoints"][mi] if "midpoints" in results else None
            d = max(mv.diagonal, 1e-30)
            mesh_reports.append(
                MeshReport(
                    name=mv.name,
                    diagonal=mv.diagonal,
                    frames=fr.figures(scene_diag),
                    midpoints=mid.figures(scene_diag) if mid else None,
                    worst=_worst(mv, fr.per_vertex, fr.vertex_time, fr.times, character.skeleton.names),
                    per_frame_rel=np.concatenate(fr.per_frame) / d,
                    per_vertex_rel=fr.per_vertex / d,
                    worst_time=float(fr.times[fr.worst_index]),
                    errors_at_worst=fr.errors_at_worst,
                    positions_at_worst=fr.positions_at_worst,
                )
            )
        report.clips.append(ClipReport(cm["name"], rows.frames, mesh_reports, rows.rate, cm.get("sampling")))
        if reference in ("blender", "usd"):
            spec_frames.append((clip, t_sampled, [np.concatenate(r.reference) for r in results["frames"]]))
    if reference == "blender":
        report.blender = _against_blender(src, spec_frames, meshes)
    if reference == "usd":
        from bonevat.reference.usd import against_usd

        report.usd = against_usd(src, spec_frames, meshes, BLENDER_TOLERANCE)
    if crossfade:
        from bonevat.verify_crossfade import crossfade_figures

        if mode == "vertex":
            raise InputError("--crossfade", "a vertex-VAT bake has no bones to cross-fade")
        report.crossfade = crossfade_figures(files, character, meshes, by_name)
    from bonevat.verify_lods import lod_report

    report.mesh_lods = lod_report(files)
    return report


class _RootMotion:
    """A clip of a bake with extracted root motion: its frames' in-place deltas re-derived from the
    rig as the bake did, and the curve added back to the decoded (and the float64) results."""

    def __init__(self, meta: dict, clip: int, character, frame_deltas: np.ndarray):
        from bonevat.rootmotion import in_place, root_params

        sk = character.skeleton
        self.meta, self.clip = meta, clip
        self.slot = meta["root_motion"]["slot"]
        self.disp = np.asarray(meta["clips"][clip]["root_motion"]["displacement"])
        root = sk.names.index(meta["root_motion"]["bone"])
        self.params = root_params(frame_deltas[:, root], sk.pivots[root])
        self.in_place = in_place(frame_deltas, self.params)

    def rig_curve(self, a, b, u) -> np.ndarray:
        """(T, 3) the rig's root motion (x, z, yaw) between frames a and b at fractions u, as
        :meth:`add_back` moves the float64 states by it."""
        return self.params[a] + (self.params[b] - self.params[a]) * u[:, None]

    def decoded_curve(self, tex, frame_texels32: np.ndarray, tt: np.ndarray) -> np.ndarray:
        """(T, 3) float64: :func:`bonevat.decode.root_motion` (loop=False) at each time of tt, the
        same float32 operations on every time at once, from the clip's frames' texels (F, B, T, 4)."""
        from bonevat.decode import root_ramp_phase

        rows = tex.clips[self.clip]
        a, b, u, phase = root_ramp_phase(rows, tt, loop=False)
        dt = frame_texels32.dtype
        ea = frame_texels32[a, self.slot, 0, :3]
        eb = frame_texels32[b, self.slot, 0, :3]
        e = ea + (eb - ea) * np.asarray(u, dtype=dt)[:, None]
        ramp = np.asarray(phase, dtype=dt)[:, None] * np.asarray(self.disp, dtype=dt)
        return (e + ramp).astype(np.float64)

    def add_back(self, tex, tt, a, b, u, s4, s5, n5):
        from bonevat.decode import root_apply, root_motion

        r64 = self.params[a] + (self.params[b] - self.params[a]) * u[:, None]
        s4 = np.stack([root_apply(r64[i], s4[i]) for i in range(len(tt))])
        r32 = [
            root_motion(tex, self.slot, self.disp, self.clip, t, loop=False).astype(np.float64) for t in tt
        ]
        s5 = np.stack([root_apply(r32[i], s5[i]) for i in range(len(tt))])
        if n5 is not None:
            n5 = np.stack(
                [root_apply(r32[i], n5[i].astype(np.float64), translate=False) for i in range(len(tt))]
            )
        return s4, s5, n5


#: Agreement required between bonevat's reference and Blender's, relative to each mesh's diagonal:
#: ten times the float32 rounding both carry, far below any encoding error.
BLENDER_TOLERANCE = 1e-4
#: Blender and the spec interpolate rotations alike (nlerp vs slerp) where they differ by less.
BLENDER_SAME_CURVE_RAD = 1e-6


def _against_blender(src: Path, spec_frames, meshes: list[MeshVertices]) -> dict:
    from bonevat.reference.blender import blender_available, blender_positions, interpolation_gap

    if not blender_available():
        raise InputError("--reference blender", "needs Blender's Python module", "pip install bpy==5.0.1")
    got = blender_positions(src, [(clip.name, [float(t) for t in times]) for clip, times, _ in spec_frames])
    offset, clips, worst = 0, [], 0.0
    compared = total = 0
    for clip, times, refs in spec_frames:
        same = interpolation_gap(clip, clip.start + times) <= BLENDER_SAME_CURVE_RAD
        rows = []
        for mv, ref in zip(meshes, refs, strict=True):
            theirs = got[mv.name][offset : offset + len(times)]
            err = np.linalg.norm(theirs - ref, axis=-1)[same]
            rel = float(np.nanmax(err)) / max(mv.diagonal, 1e-30) if err.size else 0.0
            rows.append({"name": mv.name, "max_rel_error": rel})
            worst = max(worst, rel)
        compared += int(same.sum())
        total += len(times)
        offset += len(times)
        clips.append(
            {
                "name": clip.name,
                "times_compared": int(same.sum()),
                "times": len(times),
                "max_rel_error": max((r["max_rel_error"] for r in rows), default=0.0),
                "meshes": rows,
            }
        )
    return {
        "max_rel_error": worst,
        "tolerance": BLENDER_TOLERANCE,
        "pass": worst <= BLENDER_TOLERANCE,
        "times_compared": compared,
        "times": total,
        "clips": clips,
    }


def _worst(
    mv: MeshVertices, per_vertex: np.ndarray, vertex_time: np.ndarray, times: np.ndarray, names: list[str]
) -> list[dict]:
    """The WORST vertices by their largest error (V,), with the time index (V,) where it occurs."""
    order = np.argsort(-per_vertex)[:WORST]
    out = []
    for v in order:
        f = int(vertex_time[v])
        infl = [
            (names[int(b)], float(w))
            for b, w in zip(mv.src_bones[v], mv.src_weights[v], strict=True)
            if w > 0
        ]
        infl.sort(key=lambda x: -x[1])
        out.append(
            {
                "vertex": int(v),
                "error": float(per_vertex[v]),
                "rel_error": float(per_vertex[v] / max(mv.diagonal, 1e-30)),
                "time": float(times[f]),
                "bones": [{"name": n, "weight": w} for n, w in infl],
            }
        )
    return out


#: Why each source grows, and what shrinks it: the report's explanation of a source over budget.
REMEDIES = {
    "influences": "vertices have more than 4 influences and the dropped ones carried weight; "
    "re-skin with at most 4 influences in the DCC",
    "weights": "8-bit weights (UNORM8 vertex colour) round each weight by up to half a step of 1/255 "
    "(w0 of 1/1020 in the compact7 layout, which stores two more bits of it); the error "
    "is that step times how far apart the vertex's bones place it, largest on small meshes driven by "
    "bones that separate; --weight-bits 16 removes it where the engine keeps 16-bit vertex colours",
    "transform_fit": "bones hold non-uniform scale or shear that translation + quaternion cannot; "
    "--mode matrix holds them",
    "interpolation": "the motion between two frames is not a straight blend; raise --fps",
    "precision": "float16 rounding of the stored pivot motion and rotation; bake with --precision float",
}


def explain(report: VerifyReport) -> list[str]:
    """One sentence per error source that alone exceeds the p99 budget, at the sampled frames or at
    the midpoints: where it is worst, every clip / mesh it affects, and what reduces it."""
    budget = report.tolerance * P99_SHARE
    groups: dict[tuple[str, str], list[tuple[float, str]]] = {}
    for clip in report.clips:
        for m in clip.meshes:
            for label, figs in (("the sampled frames", m.frames), ("the midpoints", m.midpoints)):
                if figs is None:
                    continue
                for s in SOURCES:
                    if s == "transform_fit" and report.mode == "dqs":
                        continue  # DQS deviates from an LBS rig by design; reported apart
                    if figs.sources[s] > budget:
                        groups.setdefault((s, label), []).append((figs.sources[s], f"{clip.name} / {m.name}"))
    lines = []
    for (source, label), hits in sorted(groups.items(), key=lambda kv: -max(kv[1])[0]):
        hits.sort(reverse=True)
        worst, where = hits[0]
        others = ", ".join(w for _, w in hits[1:])
        lines.append(
            f"{source} reaches {worst:.2e} of the diagonal at {label} in {where}"
            + (f" (also {others})" if others else "")
            + f": {REMEDIES[source]}"
        )
    return lines


def rate_lines(report: VerifyReport) -> list[str]:
    """Each clip's frame rate, why the bake chose it and what its frames cost."""
    lines = ["  frame rates:"]
    for c in report.clips:
        s = c.sampling or {}
        why = s.get("reason") or ("--fps" if s.get("how") == "forced" else "")
        cost = f", {s['bytes']:,} bytes" if "bytes" in s else ""
        lines.append(f"    {c.name[:20]:<20} {c.frames:>5} frames at {c.rate:7.2f} fps{cost}  {why}".rstrip())
    return lines


def report_text(report: VerifyReport) -> str:
    """The terminal table of ``bonevat verify``."""
    d = report.to_dict()
    lines = [f"verify {report.folder} against {report.source}"]
    if report.influences != 4:
        lines[0] += f" with {report.influences} influence{'s' if report.influences > 1 else ''} per vertex"
    head = (
        f"  {'clip':<14} {'mesh':<18} {'max':>9} {'p99':>9} {'mean':>9} {'max rel':>9} {'p99 rel':>9} "
        f"{'normal°':>8} {'mid max rel':>11} {'mid scene':>9}"
    )
    lines.append(head)
    for c in report.clips:
        for m in c.meshes:
            f = m.frames
            mid = f"{m.midpoints.max_rel_error:11.2e}" if m.midpoints else f"{'-':>11}"
            scene = m.midpoints.max_scene_rel if m.midpoints else None
            mid += f" {scene:9.2e}" if scene is not None else f" {'-':>9}"
            lines.append(
                f"  {c.name[:14]:<14} {m.name[:18]:<18} {f.max_error:9.2e} {f.p99_error:9.2e} "
                f"{f.mean_error:9.2e} {f.max_rel_error:9.2e} {f.p99_rel_error:9.2e} "
                f"{f.normal_max_deg:8.3f} {mid}"
            )
    src = d["sources"]
    mids = d["midpoints"]
    if "max_scene_rel" in mids:
        lines.append(
            f"  between frames (midpoints): max {mids['max_rel_error']:.2e}, "
            f"p99 {mids['p99_rel_error']:.2e} of each mesh's diagonal; max {mids['max_scene_rel']:.2e}, "
            f"p99 {mids['p99_scene_rel']:.2e} of the character's {report.scene_diagonal:.3g} diagonal"
        )
    lines += rate_lines(report)
    lines.append(
        "  error by source (max, relative, sampled frames): "
        + ", ".join(f"{s} {src[s]:.1e}" for s in SOURCES)
    )
    if report.influences != 4:
        lines.append(
            "  influence LOD: the weights step includes keeping the strongest "
            + ("influence" if report.influences == 1 else f"{report.influences} influences")
            + ", renormalised (BV_INFLUENCES)"
        )
    worst_clip = max(report.clips, key=lambda c: c.combined("frames")["max_rel_error"])
    worst_mesh = max(worst_clip.meshes, key=lambda m: m.frames.max_rel_error)
    lines.append(f"  worst vertices ({worst_clip.name} / {worst_mesh.name}):")
    for w in worst_mesh.worst:
        bones = ", ".join(f"{b['name']} {b['weight']:.2f}" for b in w["bones"][:4])
        lines.append(
            f"    #{w['vertex']:<6} {w['error']:.3g} ({w['rel_error']:.2e}) at t={w['time']:.3f} s  [{bones}]"
        )
    for line in explain(report):
        lines.append(f"  over budget: {line}")
    if report.mode == "dqs":
        dev = d["sources"]["transform_fit"]
        lines.append(
            f"  dqs: figures are parity with dual quaternion skinning of the rig; DQS departs from the "
            f"LBS-authored rig by up to {dev:.2e} of the diagonal (no candy-wrapper collapse, some "
            "bulging at bent joints)"
        )
    if report.blender is not None:
        b = report.blender
        lines.append(
            f"  reference vs Blender: max {b['max_rel_error']:.2e} of the diagonal (tolerance "
            f"{b['tolerance']:.0e}) over {b['times_compared']} of {b['times']} sampled frames "
            "(the others fall between rotation keys, where Blender's nlerp departs from the spec's slerp)"
        )
    if report.usd is not None:
        u = report.usd
        lines.append(
            f"  reference vs UsdSkel: max {u['max_rel_error']:.2e} of the diagonal (tolerance "
            f"{u['tolerance']:.0e}) over {u['times_compared']} of {u['times']} sampled frames"
            + (
                " (the others fall between time samples where USD interpolates half-precision "
                "scales in half precision, or a rigid part's xformOps one by one)"
                if u["times_compared"] < u["times"]
                else ""
            )
        )
    if report.crossfade is not None:
        from bonevat.verify_crossfade import crossfade_text

        lines.extend(crossfade_text(report.crossfade))
    if report.mesh_lods is not None:
        from bonevat.verify_lods import lod_text

        lines.extend(lod_text(report.mesh_lods))
    v = d["velocity"]
    if "velocity_max_rel" in v:
        lines.append(
            f"  velocity (motion vectors, dt = 1/{1 / v['dt']:.0f} s): error max "
            f"{v['velocity_max_rel']:.2e}, "
            f"p99 {v['velocity_p99_rel']:.2e} mesh diagonals per second at the sampled frames (informative)"
        )
    verdict = "PASS" if report.passed else "FAIL"
    lines.append(
        f"{verdict}: max {d['max_rel_error']:.2e} (tolerance {report.tolerance:.1e}), p99 "
        f"{d['p99_rel_error']:.2e} (tolerance {report.tolerance * P99_SHARE:.1e}) of the mesh diagonal "
        "at the sampled frames"
        + (
            "; mesh LODs broken (above)"
            if report.mesh_lods is not None and not report.mesh_lods["pass"]
            else ""
        )
    )
    return "\n".join(lines)
