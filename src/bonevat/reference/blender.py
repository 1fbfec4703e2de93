"""Blender as an independent reference: its own glTF importer and armature deformation.

``bpy`` (``pip install bpy==5.0.1``, Python 3.11) is never imported here: :func:`blender_positions`
runs :mod:`bonevat.reference.blender_worker` in a subprocess, which imports the source with
Blender's importer and evaluates the depsgraph at each requested time. This module then maps
Blender's vertices back onto the source's (Blender drops unreferenced vertices and could reorder
them): every vertex is matched on its world position in several poses at once (the rest pose and a
few keyframe poses of the requested clips), since coincident twins with different weights only
separate in some poses. The source side of that match is the glTF-spec pose of
:mod:`bonevat.anim.pose`; it only picks the correspondence, within ``match_tolerance`` of the
mesh's diagonal, and every position returned is Blender's own.

Blender against the glTF 2.0 spec (bpy 5.0.1, measured on the shared assets and on variants of
RiggedSimple with sparse, CUBICSPLINE, STEP and unnormalised keys):

* Rotation keys: the importer writes the quaternion components as separate LINEAR F-curves and
  Blender normalises the interpolated quaternion (nlerp); the spec interpolates along the arc
  (slerp). Both agree at keyframes and exactly halfway between them, and differ elsewhere by
  O(θ³) for keys θ apart: up to 3.4e-2 of the diagonal on RobotExpressive's Punch, 1.5e-4 on
  Soldier's Run, 4.8e-5 on CesiumMan. The spec is right; with quaternion F-curves Blender cannot do
  otherwise. :func:`interpolation_gap` gives the angle by which they differ at any time; with nlerp
  in place of slerp the spec pose matches Blender everywhere to float32 rounding (≤ 1.2e-5).
* CUBICSPLINE: the importer drops the glTF tangents and lets Blender pick AUTO Bézier handles
  (``values[1::3]``, "TODO manage tangent"), so between keys the curve is not the spec's Hermite
  spline (0.18 of the diagonal on a test file). The spec is right. At keyframes both pass through
  the key values. (None of the shared assets uses CUBICSPLINE.)
* Weights: Blender divides each vertex's blend by the sum of its weights; the spec formula uses
  them as stored, and the spec requires them to sum to 1 (Khronos glTF PR #1352). They differ only
  for files that break that rule; the shared assets' sums are within 4.3e-8 of 1.
* The same on both sides: STEP keys (Blender CONSTANT; the worker rounds each frame to float32 as
  the importer rounds key frames, so a time exactly at a key lands on it), times before the first
  and after the last key (both hold the end values), key times (written as ``t · fps`` frames, not
  rounded to whole frames), joint-parented meshes and a skinned mesh's ignored node transform.
* Morph targets are not baked by bonevat; by default Blender's shape keys are held at 0 here too.

So a strict comparison with the spec belongs at times where :func:`interpolation_gap` is ~0:
every keyframe, and anywhere in clips whose rotation keys are dense enough.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from bonevat.anim.pose import rest_world_matrices, world_matrices
from bonevat.errors import BonevatError
from bonevat.model import Clip, Scene

#: How far (fraction of the mesh's bounding-box diagonal, in every matching pose) a Blender vertex
#: may lie from the source vertex it is matched to.
MATCH_TOLERANCE = 1e-3

#: Seconds after a keyframe at which the matching poses are taken: close enough that Blender's
#: interpolation equals the spec's, far enough that STEP keys are past their jump in float32 frames.
_AFTER_KEY = 1e-4


class BlenderError(BonevatError):
    """Blender could not produce the reference (missing, failed, or its vertices do not match)."""


def blender_available() -> bool:
    """Whether the ``bpy`` module is installed (without importing it)."""
    return importlib.util.find_spec("bpy") is not None


def reference_meshes(scene: Scene) -> list[int]:
    """Node indices, in the default scene, of every skinned mesh and every mesh below a joint."""
    joints = {int(j) for skin in scene.skins for j in skin.joints}
    out, stack = [], list(reversed(scene.roots))
    while stack:
        i = stack.pop()
        node = scene.nodes[i]
        stack.extend(reversed(node.children))
        if node.mesh is None:
            continue
        p = node.parent
        while p >= 0 and p not in joints:
            p = scene.nodes[p].parent
        if node.skin is not None or p >= 0:
            out.append(i)
    return out


def spec_positions(scene: Scene, node: int, clip: Clip | None, times: np.ndarray) -> np.ndarray:
    """glTF-spec world positions (T, V, 3) of mesh node ``node`` at clip-absolute ``times``.

    Skinned: Σ_j w_j · (W_joint_j(t) · IBM_j) · v, the mesh node's own transform ignored; otherwise
    W_node(t) · v. ``clip=None`` is the rest (default) pose.
    """
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    n = scene.nodes[node]
    if clip is None:
        world = np.broadcast_to(rest_world_matrices(scene), (len(times), len(scene.nodes), 4, 4))
    else:
        world = world_matrices(scene, clip, times)
    parts = []
    for prim in scene.meshes[n.mesh].primitives:
        v = prim.positions
        if n.skin is None:
            m = world[:, node]
            parts.append(np.einsum("tij,vj->tvi", m[:, :3, :3], v) + m[:, None, :3, 3])
            continue
        skin = scene.skins[n.skin]
        joint_mats = world[:, skin.joints] @ skin.inverse_binds  # (T, J, 4, 4)
        out = np.zeros((len(times), len(v), 3))
        for k in range(prim.joints.shape[1]):
            m = joint_mats[:, prim.joints[:, k]]  # (T, V, 4, 4)
            posed = np.einsum("tvij,vj->tvi", m[..., :3, :3], v) + m[..., :3, 3]
            out += prim.weights[None, :, k, None] * posed
        parts.append(out)
    return np.concatenate(parts, axis=1)


def interpolation_gap(clip: Clip, times: np.ndarray) -> np.ndarray:
    """(T,) the largest rotation angle (radians) by which Blender's curves differ from the spec's at
    clip-absolute ``times``, over the clip's channels: nlerp vs slerp on LINEAR rotation keys
    (exact, since both lie on the same arc), ``inf`` between the keys of any CUBICSPLINE channel
    (Blender ignores its tangents). 0 at keyframes, on STEP channels and on translation / scale.
    """
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    gap = np.zeros(len(times))
    for ch in clip.channels:
        if len(ch.times) < 2 or ch.interpolation == "STEP":
            continue
        if ch.interpolation == "LINEAR" and ch.path != "rotation":
            continue
        k = np.clip(np.searchsorted(ch.times, times, side="right") - 1, 0, len(ch.times) - 2)
        t0, t1 = ch.times[k], ch.times[k + 1]
        u = np.clip((times - t0) / (t1 - t0), 0.0, 1.0)
        at_key = (np.abs(times - t0) <= 1e-9) | (np.abs(times - t1) <= 1e-9) | (u <= 0.0) | (u >= 1.0)
        if ch.interpolation == "CUBICSPLINE":
            gap = np.where(at_key, gap, np.inf)
            continue
        q = ch.values / np.linalg.norm(ch.values, axis=1, keepdims=True)
        theta = np.arccos(np.clip(np.abs(np.sum(q[k] * q[k + 1], axis=1)), 0.0, 1.0))
        nlerp = np.arctan2(u * np.sin(theta), 1.0 - u + u * np.cos(theta))
        err = np.where(at_key, 0.0, 2.0 * np.abs(u * theta - nlerp))
        gap = np.maximum(gap, err)
    return gap


def _referenced(scene: Scene, node: int) -> np.ndarray:
    """(V,) bool: the vertices some index of their primitive uses (Blender imports only those)."""
    masks = []
    for prim in scene.meshes[scene.nodes[node].mesh].primitives:
        mask = np.zeros(prim.vertex_count, dtype=bool)
        if prim.indices is None:
            mask[:] = True
        else:
            idx = prim.indices[prim.indices < prim.vertex_count]
            mask[idx] = True
        masks.append(mask)
    return np.concatenate(masks)


def _animation_indices(source: Path) -> dict[str, int]:
    """glTF animation index of each clip name as bonevat's reader names them (first one wins)."""
    import pygltflib

    gltf = pygltflib.GLTF2().load(str(source))
    out: dict[str, int] = {}
    for i, anim in enumerate(gltf.animations or []):
        out.setdefault(anim.name or f"clip{i}", i)
    return out


def _matching_times(clip: Clip, count: int) -> list[float]:
    """Up to ``count`` clip-absolute times just after keyframes, spread over the clip."""
    keys = np.unique(np.concatenate([c.times for c in clip.channels]))
    keys = keys[(keys >= clip.start) & (keys < clip.end)]
    if len(keys) == 0:
        return []
    picks = np.unique(np.linspace(0, len(keys) - 1, count + 2)[1:-1].round().astype(int))
    if len(keys) < 3:
        picks = np.arange(len(keys))
    return [float(keys[p]) + _AFTER_KEY for p in picks]


def _run_worker(
    request: dict, timeout: float, module: str = "bonevat.reference.blender_worker"
) -> dict[str, np.ndarray]:
    """Run ``module`` (a bpy worker) on ``request`` in a subprocess; its .npz output, or {} for a
    request that writes none (``request["output"]`` not an .npz)."""
    cmd = [sys.executable, "-m", module]
    try:
        proc = subprocess.run(
            cmd, input=json.dumps(request), capture_output=True, text=True, timeout=timeout, check=False
        )
    except subprocess.TimeoutExpired:
        raise BlenderError(f"Blender did not finish {request['source']} within {timeout:.0f} s") from None
    if proc.returncode != 0:
        lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
        last = lines[-1].strip() if lines else f"exit status {proc.returncode}, no message"
        raise BlenderError(f"Blender failed on {request['source']}: {last}")
    if not str(request["output"]).endswith(".npz"):
        return {}
    with np.load(request["output"]) as data:
        return {k: data[k] for k in data.files}


def blender_positions(
    source: str | Path,
    requests: list[tuple[str, list[float]]],
    *,
    morph_targets: bool = False,
    match_tolerance: float = MATCH_TOLERANCE,
    timeout: float = 600.0,
) -> dict[str, np.ndarray]:
    """For each (clip_name, times) with times in seconds from the clip's first keyframe, Blender's
    deformed vertex positions of every skinned or joint-parented mesh of the source, by mesh NODE
    name (glTF node name): array (T_total, V, 3) float64, where T_total = sum of len(times) in
    request order, V = the source mesh's vertex count (all primitives of the glTF mesh,
    concatenated in primitive order), in the SOURCE's vertex order and in glTF world coordinates
    (Y up, the file's units).

    A vertex that no index of its primitive uses is not imported by Blender; its rows are NaN.
    ``morph_targets``: let Blender play the clips' morph-weight channels (by default shape keys are
    held at 0, the base mesh, which is what bonevat bakes). A node name used twice is returned as
    ``"name#<node index>"`` for the later ones. Raises :class:`BlenderError`.
    """
    from bonevat.io.gltf_reader import read_gltf

    source = Path(source)
    if source.suffix.lower() in (".fbx", ".blend"):
        from bonevat.reference.blender_source import blender_source_positions

        return blender_source_positions(source, requests, match_tolerance=match_tolerance, timeout=timeout)
    if not blender_available():
        raise BlenderError("Blender's Python module is not installed (pip install bpy==5.0.1)")
    scene = read_gltf(source)
    clips: dict[str, Clip] = {}
    for c in scene.clips:
        clips.setdefault(c.name, c)  # the first of a name, as _animation_indices
    nodes = reference_meshes(scene)
    if not nodes:
        raise BlenderError(f"{source} has no skinned or joint-parented mesh")

    samples: list[dict] = []
    sample_clips: list[tuple[Clip | None, float]] = []
    # Matching poses: the rest pose, then poses just after keyframes of the requested clips.
    samples.append({"animation": None, "time": 0.0, "morphs": False})
    sample_clips.append((None, 0.0))
    requested = list(dict.fromkeys(name for name, _ in requests))
    anim_index = _animation_indices(source)
    for name in requested:
        if name not in clips or name not in anim_index:
            raise BlenderError(f"{source} has no clip named '{name}' (it has {sorted(clips)})")
    per_clip = 3 if len(requested) == 1 else 2
    for name in requested[:3]:
        clip = clips[name]
        for t in _matching_times(clip, per_clip):
            samples.append({"animation": anim_index[name], "time": t, "morphs": False})
            sample_clips.append((clip, t))
    n_match = len(samples)
    for name, times in requests:
        clip, index = clips[name], anim_index[name]
        for t in times:
            samples.append({"animation": index, "time": clip.start + float(t), "morphs": morph_targets})

    with tempfile.TemporaryDirectory(prefix="bonevat-blender-") as tmp:
        request = {
            "source": str(source.resolve()),
            "output": os.path.join(tmp, "positions.npz"),
            "meshes": [{"key": f"m{k}", "node": n} for k, n in enumerate(nodes)],
            "samples": samples,
        }
        data = _run_worker(request, timeout)

    out: dict[str, np.ndarray] = {}
    for k, node in enumerate(nodes):
        got = data[f"m{k}"]  # (S, V_blender, 3)
        name = scene.nodes[node].name
        feats_src = np.concatenate(
            [spec_positions(scene, node, clip, np.array([t]))[0] for clip, t in sample_clips], axis=1
        )  # (V, 3 * n_match)
        feats_bl = got[:n_match].transpose(1, 0, 2).reshape(got.shape[1], -1)
        keep = _referenced(scene, node)
        index = _match(feats_src, keep, feats_bl, match_tolerance, name, source)
        result = np.full((len(samples) - n_match, len(keep), 3), np.nan)
        result[:, keep] = got[n_match:][:, index]
        if name in out:
            name = f"{name}#{node}"
        out[name] = result
    return out


def _match(
    src: np.ndarray, keep: np.ndarray, bl: np.ndarray, tolerance: float, name: str, source: Path
) -> np.ndarray:
    """For each kept row of ``src`` (V, 3P) the nearest row of ``bl``; raise if any is too far."""
    if len(bl) == 0:
        raise BlenderError(f"{source}: Blender's mesh '{name}' has no vertices")
    rest = src[:, :3]
    diag = float(np.linalg.norm(rest.max(axis=0) - rest.min(axis=0))) or 1.0
    ids = np.flatnonzero(keep)
    src = src[ids]
    try:
        from scipy.spatial import cKDTree

        _, index = cKDTree(bl).query(src)
    except ImportError:
        index = np.empty(len(src), dtype=np.int64)
        b2 = np.einsum("ij,ij->i", bl, bl)
        for lo in range(0, len(src), 256):
            index[lo : lo + 256] = np.argmin(b2[None, :] - 2.0 * src[lo : lo + 256] @ bl.T, axis=1)
    per_pose = np.linalg.norm((bl[index] - src).reshape(len(src), -1, 3), axis=2).max(axis=1)
    worst = int(np.argmax(per_pose)) if len(per_pose) else 0
    if len(per_pose) and per_pose[worst] > tolerance * diag:
        raise BlenderError(
            f"{source}: vertex {ids[worst]} of mesh '{name}' has no Blender vertex within "
            f"{tolerance:g} of the mesh's diagonal in every matching pose (the nearest is "
            f"{per_pose[worst] / diag:.3g} of it away)"
        )
    return index
