"""The Blender side of :mod:`bonevat.reference.blender`; runs only in its own subprocess.

``python -m bonevat.reference.blender_worker`` reads one JSON request on stdin::

    {"source": path, "output": path.npz,
     "meshes": [{"key": "m0", "node": 4}, ...],                 # glTF node indices
     "samples": [{"animation": 0 | null, "time": s, "morphs": false}, ...]}

imports ``source`` with Blender's own glTF importer into an empty scene, and for every sample
(a glTF animation index, or null for the rest pose, at a clip-absolute time in seconds) writes the
evaluated (armature-deformed) vertex positions of every requested mesh node, in Blender's vertex
order, in glTF world coordinates (Y up), to ``output``: one (S, V_blender, 3) float64 array per
mesh key, plus ``meta``, a JSON string. On failure it exits non-zero with one line on stderr.

Importer options, chosen to keep the deformation faithful to the glTF spec:

* ``guess_original_bind_pose=True``: Blender has no inverse bind matrices; its armature deforms a
  mesh by ``pose · rest⁻¹`` of each bone, and the importer first "pre-skins" the vertices into the
  edit-bone pose (``Σ w·B_j·IBM_j·v``). That composition equals the glTF skinning only when every
  ``B_j·IBM_j`` is the same matrix, i.e. when the edit bones sit at the pose the inverse bind matrices
  were made from. With the option off the edit bones are the nodes' default pose, which need not be
  the bind pose: Soldier's is not, and it then differs by 9e-4 of its diagonal (cross terms of the
  two sums at vertices with several influences).
* ``bone_heuristic="TEMPERANCE"``: edit bones as long as the distance to their children. The
  default "BLENDER" divides every bone length by the armature object's scale, while the offset that
  the importer gives bone-parented objects (Blender puts them at the bone's tail) uses the undivided
  length: RobotExpressive (armature scale 100) then has its joint-parented meshes off by up to 0.58
  of their diagonal. It also makes Soldier's bones 840 times too long (armature scale 0.0012), which
  costs 4e-5 of the diagonal in Blender's float32 bone matrices. With "TEMPERANCE" both are at
  float32 rounding (1e-6..1e-5 of the diagonal).
* ``merge_vertices=False``: the importer keeps one Blender vertex per referenced glTF vertex
  (merging would weld seams, which is harmless for positions but loses the one-to-one mapping).
* ``disable_bone_shape=True``: no helper icosphere mesh (whose name could shadow a node's).
* ``import_shading`` only decides normals and smooth flags, never positions: left at its default.
* ``import_pack_images=False``: textures play no part, and packing them only costs time.

Two importer steps are intercepted (in this process only): ``BlenderScene.create`` to keep the
importer's own map from glTF node / animation indices to Blender objects and NLA track names
(names alone are not unique in glTF), and ``BlenderAnimation.restore_animation``, which would make
the first animation active; the first depsgraph evaluation then writes that animation's values
at frame 1 back into the pose bones, and the default (rest) pose, which every node that a clip
does not animate must hold, would be lost.

Blender evaluates the F-curves the importer writes at frame ``key_time · fps · fps_base`` (the
importer's own mapping, scene fps 24 in factory settings), so a clip-absolute time t is frame
``t · fps · fps_base``, with the action assigned directly to each object (not through the NLA
strip, which would shift it to the scene's start frame).
"""

from __future__ import annotations

import json
import math
import os
import sys
import traceback

#: Blender glTF importer options (see the module docstring); a request may override them.
IMPORT_OPTIONS = {
    "guess_original_bind_pose": True,
    "bone_heuristic": "TEMPERANCE",
    "merge_vertices": False,
    "disable_bone_shape": True,
    "import_pack_images": False,
}


def _fail(message: str) -> None:
    sys.stderr.write(f"\nblender_worker: {message}\n")
    sys.stderr.flush()
    sys.exit(1)


def _install_hooks(captured: dict) -> None:
    import io_scene_gltf2.blender.imp.animation as imp_animation
    import io_scene_gltf2.blender.imp.scene as imp_scene

    create = imp_scene.BlenderScene.create

    def capture_create(gltf):
        captured["gltf"] = gltf
        return create(gltf)

    imp_scene.BlenderScene.create = staticmethod(capture_create)
    imp_animation.BlenderAnimation.restore_animation = staticmethod(lambda gltf, name: None)


def _animated_ids():
    """Objects and shape-key datablocks the importer may have animated."""
    import bpy

    out = []
    for obj in bpy.data.objects:
        out.append(obj)
        if obj.type == "MESH" and obj.data.shape_keys is not None:
            out.append(obj.data.shape_keys)
    return out


def _snapshot():
    """The state after import (the glTF default pose): object and pose-bone TRS, shape-key values."""
    import bpy

    state = []
    for obj in bpy.data.objects:
        state.append((obj, "obj", (obj.rotation_mode, tuple(obj.location), tuple(obj.rotation_quaternion))))
        state.append((obj, "scale", tuple(obj.scale)))
        state.append((obj, "euler", tuple(obj.rotation_euler)))
        if obj.type == "ARMATURE":
            for pb in obj.pose.bones:
                state.append(
                    (
                        pb,
                        "bone",
                        (
                            pb.rotation_mode,
                            tuple(pb.location),
                            tuple(pb.rotation_quaternion),
                            tuple(pb.scale),
                            tuple(pb.rotation_euler),
                        ),
                    )
                )
        if obj.type == "MESH" and obj.data.shape_keys is not None:
            for kb in obj.data.shape_keys.key_blocks:
                state.append((kb, "key", kb.value))
    return state


def _restore(state, morphs: bool) -> None:
    for target, what, value in state:
        if what == "obj":
            target.rotation_mode, target.location, target.rotation_quaternion = value
        elif what == "scale":
            target.scale = value
        elif what == "euler":
            target.rotation_euler = value
        elif what == "bone":
            mode, loc, quat, scale, euler = value
            target.rotation_mode = mode
            target.location, target.rotation_quaternion = loc, quat
            target.scale, target.rotation_euler = scale, euler
        elif what == "key":
            # Without morphs every shape key is held at 0: the base mesh, as bonevat bakes it.
            target.value = value if morphs else 0.0


def _activate(track_name: str | None, morphs: bool) -> None:
    """Make the glTF animation with NLA track ``track_name`` the active action (None: no action)."""
    import bpy

    for data in _animated_ids():
        ad = data.animation_data
        if ad is None:
            continue
        is_key = isinstance(data, bpy.types.Key)
        strip = None
        if track_name is not None and (morphs or not is_key):
            for track in ad.nla_tracks:
                if track.name == track_name and len(track.strips):
                    strip = track.strips[0]
                    break
        if strip is None:
            if ad.action is not None:
                ad.action_slot = None
            ad.action = None
        else:
            ad.action = strip.action
            ad.action_slot = strip.action_slot


def _positions(obj, depsgraph, np):
    """Evaluated vertex positions of ``obj`` in glTF world coordinates, (V, 3) float64."""
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
    finally:
        ev.to_mesh_clear()
    m = np.array(ev.matrix_world, dtype=np.float64)
    world = co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    # The importer maps glTF (x, y, z) to Blender (x, -z, y) times 1/scale_length; undo it.
    return np.stack([world[:, 0], world[:, 2], -world[:, 1]], axis=1)


def run(request: dict) -> None:
    import bpy
    import numpy as np

    if not os.path.isfile(request["source"]):
        _fail(f"{request['source']} does not exist")
    captured: dict = {}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    try:
        _install_hooks(captured)
    except (ImportError, AttributeError) as exc:
        _fail(f"this Blender's glTF importer is not the one this worker was written for ({exc})")
    options = dict(IMPORT_OPTIONS, **request.get("import_options", {}))
    result = bpy.ops.import_scene.gltf(filepath=request["source"], **options)
    if "FINISHED" not in result or "gltf" not in captured:
        _fail(f"Blender's glTF importer did not import {request['source']} ({sorted(result)})")
    gltf = captured["gltf"]
    scene = bpy.context.scene
    unit = scene.unit_settings.scale_length

    by_node = {}
    for vnode in gltf.vnodes.values():
        idx = getattr(vnode, "mesh_node_idx", None)
        if idx is not None and getattr(vnode, "blender_object", None) is not None:
            by_node[idx] = vnode.blender_object
    objects = {}
    for m in request["meshes"]:
        obj = by_node.get(m["node"])
        if obj is None or obj.type != "MESH":
            _fail(f"Blender's importer made no mesh object for glTF node {m['node']}")
        objects[m["key"]] = obj
    tracks = [getattr(a, "track_name", None) for a in (gltf.data.animations or [])]

    state = _snapshot()
    fps = scene.render.fps * scene.render.fps_base  # the importer's key-time → frame factor
    samples = request["samples"]
    out = {k: None for k in objects}
    current = ("unset",)
    for s, sample in enumerate(samples):
        anim = sample["animation"]
        morphs = bool(sample.get("morphs", False))
        if (anim, morphs) != current:
            track = None
            if anim is not None:
                if not 0 <= anim < len(tracks) or tracks[anim] is None:
                    _fail(f"the glTF has no animation {anim}")
                track = tracks[anim]
            _activate(track, morphs)
            _restore(state, morphs)
            current = (anim, morphs)
        # Rounded to float32 first, the frame is what the importer stored for a key at this very
        # time (float32(key · fps)); Blender's float32 scene time (frame + subframe) then is exactly
        # that value, and a STEP key is not missed by an ulp.
        frame = float(np.float32(float(sample["time"]) * fps))
        whole = math.floor(frame)
        scene.frame_set(int(whole), subframe=frame - whole)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for key, obj in objects.items():
            pos = _positions(obj, depsgraph, np) * unit
            if out[key] is None:
                out[key] = np.empty((len(samples), len(pos), 3))
            out[key][s] = pos
    meta = {
        "blender": bpy.app.version_string,
        "fps": fps,
        "objects": {k: o.name for k, o in objects.items()},
        "tracks": tracks,
    }
    arrays = {k: (v if v is not None else np.empty((0, 0, 3))) for k, v in out.items()}
    np.savez(request["output"], meta=np.array(json.dumps(meta)), **arrays)


def main() -> None:
    try:
        request = json.loads(sys.stdin.read())
    except ValueError as exc:
        _fail(f"the request on stdin is not JSON ({exc})")
    try:
        run(request)
    except SystemExit:
        raise
    except BaseException as exc:
        traceback.print_exc(file=sys.stderr)
        _fail(f"{exc.__class__.__name__}: {exc}")


if __name__ == "__main__":
    main()
