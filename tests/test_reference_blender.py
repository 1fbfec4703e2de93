"""Blender's importer and armature deformation against the glTF-spec pose, on the shared assets.

The reference here is the spec formula in float64 on bonevat's own curves and node hierarchy: a
skinned vertex is Σ_j w_j · (W_joint_j(t) · IBM_j) · v (the mesh node's transform ignored), any
other mesh's is W_node(t) · v. Blender must agree to 1e-4 of each mesh's bounding-box diagonal
wherever its curves are the spec's: at keyframes, on translation / scale / STEP curves, and
between rotation keys only where Blender's nlerp and the spec's slerp differ by < 1e-6 rad
(:func:`bonevat.reference.blender.interpolation_gap`). Blender interpolates rotation keys by
normalising the component-wise lerp; the spec says slerp, so there the spec is right and Blender
is off (up to 3e-2 of the diagonal on RobotExpressive's Punch, between keys). A second reference
with nlerp in place of slerp shows that this is the only difference: Blender matches that one at
every time.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ASSET_NAMES, asset, need_tool

import bonevat.anim.curves as curves
from bonevat.anim.pose import world_matrices
from bonevat.anim.transforms import quat_normalize
from bonevat.io.gltf_reader import read_gltf
from bonevat.reference.blender import (
    BlenderError,
    blender_available,
    blender_positions,
    interpolation_gap,
    reference_meshes,
)

TOLERANCE = 1e-4  # of each mesh's bounding-box diagonal
EXACT_ANGLE = 1e-6  # radians of nlerp-vs-slerp difference below which a time is compared to the spec
#: Clips per asset (all of them where not named): RobotExpressive has 14, these cover its largest
#: rotation steps (Punch, Running) and its rigidly parented parts.
CLIPS = {"RobotExpressive": ["Punch", "Running", "Wave", "Death"]}
MAX_KEYS = 10  # keyframes sampled per clip, each followed by two in-between times


def _nlerp(q0, q1, u):
    d = np.sum(q0 * q1, axis=-1)
    q1 = np.where(d[..., None] < 0.0, -q1, q1)
    return quat_normalize((1.0 - u)[..., None] * q0 + u[..., None] * q1)


def _spec(scene, node, clip, times):
    """(T, V, 3) float64 world positions of mesh node ``node`` per the glTF spec, clip-absolute times."""
    world = world_matrices(scene, clip, np.asarray(times, dtype=np.float64))
    n = scene.nodes[node]
    out = []
    for prim in scene.meshes[n.mesh].primitives:
        v = np.concatenate([prim.positions, np.ones((prim.vertex_count, 1))], axis=1)
        if n.skin is None:
            out.append(np.einsum("tij,vj->tvi", world[:, node], v)[..., :3])
            continue
        skin = scene.skins[n.skin]
        joint = world[:, skin.joints] @ skin.inverse_binds  # (T, J, 4, 4)
        acc = np.zeros((len(times), prim.vertex_count, 4))
        for k in range(prim.joints.shape[1]):
            m = joint[:, prim.joints[:, k]]  # (T, V, 4, 4)
            acc += prim.weights[None, :, k, None] * np.einsum("tvij,vj->tvi", m, v)
        out.append(acc[..., :3])
    return np.concatenate(out, axis=1)


def _times(clip) -> tuple[np.ndarray, np.ndarray]:
    """Seconds from the clip's first keyframe: keyframes, in-betweens, before and after; is-key mask."""
    keys = np.unique(np.concatenate([c.times for c in clip.channels]))
    picks = np.unique(np.linspace(0, len(keys) - 1, min(MAX_KEYS, len(keys))).round().astype(int))
    times, is_key = [], []
    for p in picks:
        times.append(keys[p])
        is_key.append(True)
        if p + 1 < len(keys):
            for f in (0.27, 0.5):
                times.append(keys[p] + f * (keys[p + 1] - keys[p]))
                is_key.append(False)
    times += [clip.start - 0.1, clip.end + 0.25]
    is_key += [False, False]
    return np.array(times) - clip.start, np.array(is_key)


@pytest.fixture(scope="module", params=ASSET_NAMES)
def compared(request):
    """(scene, [(clip, seconds from its first key, is-key mask)], Blender positions) for one asset."""
    need_tool(blender_available(), "Blender's Python module (pip install bpy==5.0.1)")
    path = asset(request.param)
    scene = read_gltf(path)
    names = CLIPS.get(request.param, [c.name for c in scene.clips])
    clips = [next(c for c in scene.clips if c.name == name) for name in names]
    sampled = [(c, *_times(c)) for c in clips]
    got = blender_positions(path, [(c.name, list(t)) for c, t, _ in sampled])
    return scene, sampled, got


def _errors(scene, sampled, got):
    """{mesh name: (T_total,) largest distance / diagonal} of Blender's positions from ``_spec``."""
    out = {}
    for node in reference_meshes(scene):
        name = scene.nodes[node].name
        rest = _spec(scene, node, None, [0.0])[0]
        diag = np.linalg.norm(rest.max(axis=0) - rest.min(axis=0))
        ref = np.concatenate([_spec(scene, node, c, t + c.start) for c, t, _ in sampled])
        assert got[name].shape == ref.shape
        out[name] = np.linalg.norm(got[name] - ref, axis=2).max(axis=1) / diag
    return out


def test_blender_matches_spec_where_curves_agree(compared):
    scene, sampled, got = compared
    assert set(got) == {scene.nodes[n].name for n in reference_meshes(scene)}
    exact = np.concatenate([interpolation_gap(c, t + c.start) <= EXACT_ANGLE for c, t, _ in sampled])
    is_key = np.concatenate([k for _, _, k in sampled])
    assert exact[is_key].all(), "every keyframe time is one where Blender's curves are the spec's"
    worst = {name: float(err[exact].max()) for name, err in _errors(scene, sampled, got).items()}
    print(f"\n{scene.path}: {exact.sum()}/{len(exact)} times: max error {max(worst.values()):.2e} of diag")
    assert max(worst.values()) <= TOLERANCE, worst


def test_blender_interpolates_rotations_by_nlerp(compared, monkeypatch):
    """At every time, in-betweens included, Blender is the spec with slerp replaced by nlerp."""
    scene, sampled, got = compared
    assert all(ch.interpolation != "CUBICSPLINE" for c, _, _ in sampled for ch in c.channels)
    monkeypatch.setattr(curves, "slerp", _nlerp)
    worst = {name: float(err.max()) for name, err in _errors(scene, sampled, got).items()}
    print(f"\n{scene.path}: every time, against nlerp: max error {max(worst.values()):.2e} of diag")
    assert max(worst.values()) <= TOLERANCE, worst


def test_unknown_clip_is_refused():
    need_tool(blender_available(), "Blender's Python module (pip install bpy==5.0.1)")
    with pytest.raises(BlenderError, match="no clip named 'Nope'"):
        blender_positions(asset("RiggedSimple"), [("Nope", [0.0])])


def test_worker_failure_names_the_last_stderr_line(tmp_path):
    need_tool(blender_available(), "Blender's Python module (pip install bpy==5.0.1)")
    from bonevat.reference.blender import _run_worker

    bogus = tmp_path / "missing.glb"
    request = {"source": str(bogus), "output": str(tmp_path / "o.npz"), "meshes": [], "samples": []}
    with pytest.raises(BlenderError, match=r"Blender failed on .*missing\.glb: blender_worker: "):
        _run_worker(request, timeout=300)
