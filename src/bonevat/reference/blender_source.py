"""Blender's armature deformation of an FBX or .blend source, as verify's independent reference.

The bake read the file through Blender's glTF exporter (:mod:`bonevat.io.blender_reader`); here
Blender imports the same file again and deforms it with its own armature modifier at each time,
with the clip's action assigned (:mod:`bonevat.io.blender_import_worker`, task ``evaluate``), so
the reference never passes through the exporter or through bonevat's glTF reading. Vertices are
matched onto bonevat's (the exporter splits them at UV seams and hard edges) by their positions
in several poses at once, as :func:`bonevat.reference.blender.blender_positions` does.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from bonevat.reference.blender import (
    MATCH_TOLERANCE,
    BlenderError,
    _match,
    _matching_times,
    reference_meshes,
    spec_positions,
)


def blender_source_positions(
    source: str | Path,
    requests: list[tuple[str, list[float]]],
    *,
    match_tolerance: float = MATCH_TOLERANCE,
    timeout: float | None = None,
) -> dict[str, np.ndarray]:
    """As :func:`bonevat.reference.blender.blender_positions`, for an .fbx or .blend ``source``:
    per (clip_name, times from the clip's start), Blender's deformed positions of every baked mesh
    by mesh node name, (T_total, V, 3) float64 in bonevat's vertex order, glTF world frame."""
    from bonevat.io.blender_reader import read_blender_source, run_import_worker

    source = Path(source)
    scene = read_blender_source(source, timeout)
    clips = {c.name: c for c in scene.clips}
    for name, _ in requests:
        if name not in clips:
            raise BlenderError(f"{source} has no clip named '{name}' (it has {sorted(clips)})")
    nodes = reference_meshes(scene)
    samples, sample_clips = [{"action": None, "time": 0.0}], [(None, 0.0)]
    requested = list(dict.fromkeys(name for name, _ in requests))
    for name in requested[:3]:
        for t in _matching_times(clips[name], 3 if len(requested) == 1 else 2):
            samples.append({"action": name, "time": t})
            sample_clips.append((clips[name], t))
    n_match = len(samples)
    for name, times in requests:
        samples += [{"action": name, "time": clips[name].start + float(t)} for t in times]
    with tempfile.TemporaryDirectory(prefix="bonevat-blender-") as tmp:
        request = {"task": "evaluate", "output": os.path.join(tmp, "positions.npz"), "samples": samples}
        data = run_import_worker(source, request, timeout)
    names = json.loads(str(data.pop("meta")))["names"]
    by_object = {obj: data[key] for key, obj in names.items()}
    out = {}
    for node in nodes:
        name = scene.nodes[node].name
        if name not in by_object:
            raise BlenderError(f"{source}: Blender has no mesh object '{name}'")
        got = by_object[name]
        feats_src = np.concatenate(
            [spec_positions(scene, node, clip, np.array([t]))[0] for clip, t in sample_clips], axis=1
        )
        feats_bl = got[:n_match].transpose(1, 0, 2).reshape(got.shape[1], -1)
        keep = np.ones(len(feats_src), dtype=bool)
        index = _match(feats_src, keep, feats_bl, match_tolerance, name, source)
        out[name] = got[n_match:][:, index]
    return out
