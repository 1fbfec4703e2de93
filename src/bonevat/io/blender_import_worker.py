"""The Blender side of :mod:`bonevat.io.blender_reader`; runs only in its own subprocess.

``python -m bonevat.io.blender_import_worker`` reads one JSON request on stdin::

    {"task": "convert", "source": path.fbx | path.blend, "output": path.glb, "meta": path.json}
    {"task": "evaluate", "source": ..., "output": path.npz,
     "samples": [{"action": name, "time": seconds}, ...]}

``convert`` imports the source with Blender's own FBX importer (or opens the .blend) and writes
it as GLB with Blender's own glTF exporter: every action (those on NLA strips included) as an
animation sampled at every frame, skins, no morph targets, Y up. ``evaluate`` imports it the same
way and writes, for every sample, each mesh object's vertices as Blender's armature deformation
places them, in the exporter's glTF world frame (Blender (x, y, z) → glTF (x, z, −y)): one
(S, V, 3) float64 array per object name. A time is ``seconds · fps`` frames, the exporter's own
mapping. On failure it exits non-zero, its reason one stderr line that starts with
:data:`bonevat.io.blender_reader.REASON_MARK` (whatever else Blender prints, tracebacks included,
the reader keeps to itself). A Python error inside Blender's importer or exporter is reported by
the stage it stopped in and the importer's file and line, never by Python's own message.

A .blend is opened with its scripts off (``use_scripts=False``): no registered text block runs and
no Python driver expression is evaluated (Blender's simple-expression drivers are not Python).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import sys
import traceback

from bonevat.io.blender_reader import REASON_MARK

#: Blender's FBX importer options: the file's own axes and unit scale, its own key times (no frame
#: offset), no image search outside the file's folder (what bonevat reads stays in it).
FBX_IMPORT = {"use_image_search": False, "use_anim": True, "ignore_leaf_bones": False, "anim_offset": 0.0}
#: Blender's glTF exporter options (see docs/sources.md).
GLTF_EXPORT = {
    "export_format": "GLB",
    "export_animations": True,
    "export_animation_mode": "ACTIONS",
    "export_force_sampling": True,
    "export_frame_step": 1,
    "export_skins": True,
    "export_morph": False,
    "export_yup": True,
    "export_apply": False,
    "export_def_bones": False,
    "use_selection": False,
}


#: What the worker is doing, named in the reason when Blender's Python raises inside it.
_stage = ["starting Blender"]
_source = [""]


def _fail(message: str) -> None:
    text = " ".join(message.split())[:300]
    sys.stderr.write(f"\n{REASON_MARK}{text}\n")
    sys.stderr.flush()
    sys.exit(1)


def _stage_is(what: str) -> None:
    _stage[0] = what


def _where(tb) -> str:
    """The innermost frame of ``tb`` in Blender's own scripts (its importers, exporters, bpy) as
    "file.py:line"; else the innermost frame's."""
    frames = traceback.extract_tb(tb)
    inside = [f for f in frames if f"{os.sep}scripts{os.sep}" in f.filename] or frames
    return f"{os.path.basename(inside[-1].filename)}:{inside[-1].lineno}" if inside else "?"


def _operator_problem(exc: RuntimeError) -> str:
    """What a Blender operator's RuntimeError says, in one line: where its Python stopped when it
    carries a traceback (Python's message never), else its last line."""
    text = str(exc).strip()
    frames = re.findall(r'File "([^"]+)", line (\d+)', text)
    if "Traceback" in text and frames:
        inside = [f for f in frames if f"{os.sep}scripts{os.sep}" in f[0]] or frames
        return f"its Python stopped at {os.path.basename(inside[-1][0])}:{inside[-1][1]}"
    lines = (
        text.replace(_source[0], os.path.basename(_source[0])).splitlines()
        if _source[0]
        else text.splitlines()
    )
    return lines[-1][:160] if lines else "no message"


def _reason(exc: BaseException) -> str:
    """One line for a Python error raised inside Blender while doing the current stage."""
    where = _where(exc.__traceback__)
    if isinstance(exc, MemoryError):
        return f"{_stage[0]}: ran out of memory ({where}); the file declares more data than it holds"
    if isinstance(exc, RecursionError):
        return f"{_stage[0]}: nested too deeply for Blender ({where})"
    return f"{_stage[0]}: Blender stopped at {where} (the file is damaged or Blender cannot handle it)"


def _fbx_settings(path: str) -> dict:
    """Units, axes and frame rate from the FBX's GlobalSettings, read with Blender's FBX parser."""
    from io_scene_fbx import import_fbx, parse_fbx
    from io_scene_fbx.fbx_utils import RIGHT_HAND_AXES

    _stage_is("reading the FBX")
    try:
        root, version = parse_fbx.parse(path)
    except OSError as exc:  # the parser's own complaints (a bad header, a block cut short)
        _fail(f"not an FBX file Blender can read ({str(exc)[:160]})")
    except MemoryError:
        raise  # stated as such by main()
    except Exception as exc:  # a struct, zlib or assertion error on damaged bytes
        _fail(f"not an FBX file Blender can read (its parser stopped at {_where(exc.__traceback__)})")
    if version < 7100:
        _fail(f"FBX version {version} is older than Blender's importer reads (7100)")
    settings = import_fbx.elem_find_first(root, b"GlobalSettings")
    props = import_fbx.elem_find_first(settings, b"Properties70") if settings is not None else None
    if props is None:
        _fail("the FBX has no GlobalSettings")

    def integer(name, default):
        return import_fbx.elem_props_get_integer(props, name, default)

    key = (
        (integer(b"UpAxis", 2), integer(b"UpAxisSign", 1)),
        (integer(b"FrontAxis", 1), integer(b"FrontAxisSign", 1)),
        (integer(b"CoordAxis", 0), integer(b"CoordAxisSign", 1)),
    )
    up, forward = {v: k for k, v in RIGHT_HAND_AXES.items()}.get(key, ("Z", "Y"))
    unit = float(import_fbx.elem_props_get_number(props, b"UnitScaleFactor", 1.0))
    return {"fbx_version": version, "unit_scale_cm": unit, "up_axis": up, "forward_axis": forward}


def _load(source: str) -> dict:
    """Import ``source`` into an empty scene; returns what is recorded about it."""
    import bpy

    _source[0] = source
    if not os.path.isfile(source):
        _fail(f"{source} does not exist")
    info: dict = {}
    if source.lower().endswith(".blend"):
        with open(source, "rb") as f:
            head = f.read(12)
        # plain, zstd-compressed (Blender's default since 3.0) or gzip-compressed (older files)
        if not head.startswith((b"BLENDER", b"\x28\xb5\x2f\xfd", b"\x1f\x8b")):
            _fail("not a .blend file (neither a BLENDER header nor a compressed one)")
        _stage_is("reading the .blend's libraries")
        folder = os.path.realpath(os.path.dirname(os.path.abspath(source)))
        outside = _library_outside(source, folder, set())
        if outside:
            _fail(f"links the library '{outside}' from outside its folder, which bonevat does not read")
        _stage_is("opening the .blend")
        try:
            bpy.ops.wm.open_mainfile(filepath=source, load_ui=False, use_scripts=False)
        except RuntimeError as exc:
            _fail(f"Blender cannot open it ({_operator_problem(exc)})")
        folder = os.path.dirname(os.path.abspath(source))
        for lib in bpy.data.libraries:
            path = os.path.abspath(bpy.path.abspath(lib.filepath))
            if os.path.commonpath([folder, path]) != folder:
                _fail(
                    f"links the library '{lib.filepath}' from outside its folder, which bonevat does not read"
                )
        info["format"] = "blend"
    else:
        info.update(_fbx_settings(source))
        bpy.ops.wm.read_factory_settings(use_empty=True)
        _contain_image_loading(os.path.dirname(os.path.abspath(source)))
        _stage_is("Blender's FBX importer")
        try:
            result = bpy.ops.import_scene.fbx(filepath=source, **FBX_IMPORT)
        except RuntimeError as exc:
            _fail(f"Blender's FBX importer refused it ({_operator_problem(exc)})")
        if "FINISHED" not in result:
            _fail(f"Blender's FBX importer did not import it ({sorted(result)})")
        info["format"] = "fbx"
        info["meters_per_unit"] = info["unit_scale_cm"] / 100.0
    _stage_is("reading the scene Blender imported")
    _rename_actions()
    scene = bpy.context.scene
    info["blender"] = bpy.app.version_string
    info["fps"] = scene.render.fps / scene.render.fps_base
    info["unit_scale_length"] = scene.unit_settings.scale_length
    armatures = [o for o in scene.objects if o.type == "ARMATURE"]
    if not armatures:
        _fail("has no armature: nothing skinned to bake")
    # An armature without meshes is an animation-only source (its clips join another source's
    # skeleton); a lone source without a skinned mesh is refused when the character is built.
    info["armatures"] = [
        {"name": a.name, "scale": list(a.matrix_world.to_scale()), "actions": _actions_of(a)}
        for a in armatures
    ]
    return info


#: A block of a .blend larger than this is not read for its library paths (a damaged length).
_MAX_BLOCK = 1 << 28
_PATHLIKE = re.compile(rb"[^\x00-\x1f]{2,1023}(?=\x00)")


def _blend_blocks(path: str):
    """(code, data) of every block of the .blend at ``path``, plain, gzip or zstd compressed, as
    Blender's own ``_blendfile_header`` reads the headers (Blender 5.0 scripts/modules); stops at
    ENDB or at the first block it cannot follow (opening the file then says what is wrong)."""
    import gzip

    import _blendfile_header as bh

    with open(path, "rb") as raw:
        head = raw.read(4)
        raw.seek(0)
        if head[:2] == b"\x1f\x8b":
            stream = gzip.open(raw, "rb")
        elif head == b"\x28\xb5\x2f\xfd":
            import zstandard

            stream = zstandard.open(raw, "rb")
        else:
            stream = raw
        try:
            header = bh.BlendFileHeader(stream)
            layout = header.create_block_header_struct()
            while True:
                block = bh.BlockHeader(stream, layout)
                if block.code == b"ENDB" or not 0 <= block.size <= _MAX_BLOCK:
                    return
                data = stream.read(block.size)
                if len(data) != block.size:
                    return
                yield block.code, data
        except Exception:  # damaged (a zstd or header error): opening the file says what is wrong
            return


def _library_outside(path: str, folder: str, seen: set[str]) -> str | None:
    """The first library path of the .blend at ``path`` (or of the libraries it links, followed
    inside ``folder``) that leads outside ``folder``, found before Blender opens anything: Blender
    reads every linked library, indirect ones included, while it opens a file. A Library block's
    paths are its NUL-terminated strings holding a separator; ``//`` means the linking file's
    folder."""
    seen.add(os.path.realpath(path))
    here = os.path.dirname(os.path.abspath(path))
    for code, data in _blend_blocks(path):
        if code != b"LI":
            continue
        for match in _PATHLIKE.finditer(data):
            text = match.group().decode("utf-8", "replace")
            if "/" not in text and "\\" not in text:
                continue
            rel = text[2:] if text.startswith("//") else text
            target = os.path.realpath(os.path.join(here, rel.replace("\\", "/")))
            if os.path.commonpath([folder, target]) != folder:
                return text
            if target not in seen and os.path.isfile(target):
                found = _library_outside(target, folder, seen)
                if found:
                    return found
    return None


def _rename_actions() -> None:
    """Drop the ``<object>|`` prefix Blender's FBX importer gives each take's action, so a clip
    is named after the FBX take (where that name is still unique)."""
    import bpy

    objects = {o.name for o in bpy.data.objects}
    wanted = {}
    for action in bpy.data.actions:
        name = action.name
        while True:  # an FBX written by Blender names its takes "<object>|<action>" too
            head, sep, rest = name.partition("|")
            if not (sep and head in objects and rest):
                break
            name = rest
        if name != action.name:
            wanted[action.name] = name
    taken = {a.name for a in bpy.data.actions} - set(wanted)
    for old, new in wanted.items():
        if new not in taken and list(wanted.values()).count(new) == 1:
            bpy.data.actions[old].name = new
            taken.add(new)


def _actions_of(obj) -> list[str]:
    import bpy

    names = []
    for action in bpy.data.actions:
        if any(fc.data_path.startswith("pose.bones") for fc in _fcurves(action)):
            names.append(action.name)
    return names


def _fcurves(action):
    """Every F-curve of ``action`` (Blender 5 keeps them in layers / strips / channelbags)."""
    if hasattr(action, "layers") and len(action.layers):
        for layer in action.layers:
            for strip in layer.strips:
                for bag in getattr(strip, "channelbags", []):
                    yield from bag.fcurves
    else:
        yield from getattr(action, "fcurves", [])


def _check_frame_ranges() -> None:
    """Refuse an action whose keys span more frames than bonevat would sample (the rule of
    :func:`bonevat.sample.frame_grid`) before the glTF exporter samples every one of them: a key
    at frame 1e15 would keep it busy for ever."""
    import bpy

    from bonevat.sample import KEYED_FRAMES_FACTOR, MAX_CLIP_FRAMES

    for action in bpy.data.actions:
        first, last = (float(x) for x in action.frame_range)
        keys = max((len(fc.keyframe_points) for fc in _fcurves(action)), default=0)
        limit = max(MAX_CLIP_FRAMES, KEYED_FRAMES_FACTOR * keys)
        if not (math.isfinite(first) and math.isfinite(last) and last - first < limit):
            _fail(
                f"action '{action.name}' runs from frame {first:.6g} to {last:.6g}, more than the "
                f"{limit:,} frames allowed for {keys} keys per channel (check its key times)"
            )


#: Images (by pointer: the importer renames them) the FBX importer asked for that lie outside the
#: source's folder; their files were never opened.
_refused_images: set[int] = set()


def _inside(folder: str, path: str) -> bool:
    real = os.path.realpath(path)
    return os.path.commonpath([folder, real]) == folder


def _contain_image_loading(folder: str) -> None:
    """Make the FBX importer's image loading (``bpy_extras.image_utils.load_image``) open only
    regular files inside ``folder``: its candidates (the path as written, joined to the folder,
    the bare file name in the folder) are resolved (symlinks followed, nothing opened) and the
    first inside the folder is loaded; when none is, the image is a 1×1 placeholder and its file
    is never opened. Left alone, the importer opens ``../elsewhere/texture.png`` relative to
    the FBX (Blender 5.0, io_scene_fbx ``blen_read_texture_image``)."""
    import bpy
    from bpy_extras import image_utils

    folder = os.path.realpath(folder)
    original = image_utils.load_image

    def load_image(imagepath, dirname="", place_holder=False, recursive=False, *args, **kwargs):
        candidates = [imagepath]
        if dirname:
            candidates += [
                os.path.join(dirname, imagepath),
                os.path.join(dirname, os.path.basename(imagepath)),
            ]
        for c in candidates:
            if os.path.isabs(c) and _inside(folder, c) and os.path.isfile(os.path.realpath(c)):
                return original(os.path.realpath(c), "", place_holder, False, *args, **kwargs)
        image = bpy.data.images.new(os.path.basename(imagepath) or "image", 1, 1)
        _refused_images.add(image.as_pointer())
        return image

    image_utils.load_image = load_image


def _outside_images(source: str) -> list[str]:
    """Drop images that are not packed and lie outside the source's folder (never read them),
    and the placeholders of images refused while importing."""
    import bpy

    folder = os.path.dirname(os.path.abspath(source))
    dropped = []
    for img in list(bpy.data.images):
        if img.as_pointer() in _refused_images and img.packed_file is None:  # unless the FBX embeds it
            dropped.append(img.name)
            bpy.data.images.remove(img)
    for img in list(bpy.data.images):
        if img.packed_file is not None or img.source not in ("FILE", "SEQUENCE", "TILED"):
            continue
        path = os.path.abspath(bpy.path.abspath(img.filepath))
        if os.path.commonpath([folder, path]) != folder or not os.path.isfile(path):
            dropped.append(img.name)
            bpy.data.images.remove(img)
    return dropped


def convert(request: dict) -> None:
    import bpy

    info = _load(request["source"])
    _check_frame_ranges()
    info["images_dropped"] = _outside_images(request["source"])
    _stage_is("Blender's glTF exporter")
    try:
        result = bpy.ops.export_scene.gltf(filepath=request["output"], **GLTF_EXPORT)
    except RuntimeError as exc:
        _fail(f"Blender's glTF exporter failed ({_operator_problem(exc)})")
    if "FINISHED" not in result or not os.path.isfile(request["output"]):
        _fail(f"Blender's glTF exporter wrote nothing ({sorted(result)})")
    with open(request["meta"], "w") as f:
        json.dump(info, f)


def _assign(action_name: str | None) -> None:
    import bpy

    action = bpy.data.actions.get(action_name) if action_name else None
    if action_name and action is None:
        _fail(f"has no action '{action_name}'")
    for obj in bpy.context.scene.objects:
        if obj.type != "ARMATURE":
            continue
        if obj.animation_data is None:
            obj.animation_data_create()
        ad = obj.animation_data
        for track in ad.nla_tracks:
            track.mute = True  # the action alone, as the exporter samples it
        ad.action = action
        if (
            action is not None
            and getattr(ad, "action_slot", None) is None
            and len(getattr(action, "slots", []))
        ):
            ad.action_slot = action.slots[0]
        if action is None:
            from mathutils import Matrix

            for pb in obj.pose.bones:
                pb.matrix_basis = Matrix.Identity(4)


def evaluate(request: dict) -> None:
    import bpy
    import numpy as np

    info = _load(request["source"])
    _stage_is("Blender's armature deformation")
    scene = bpy.context.scene
    fps = info["fps"]
    meshes = [o for o in scene.objects if o.type == "MESH"]
    out: dict = {}
    current = ("unset",)
    samples = request["samples"]
    for s, sample in enumerate(samples):
        if sample["action"] != current:
            _assign(sample["action"])
            current = sample["action"]
        frame = float(sample["time"]) * fps
        whole = math.floor(frame)
        scene.frame_set(int(whole), subframe=frame - whole)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for obj in meshes:
            ev = obj.evaluated_get(depsgraph)
            mesh = ev.to_mesh()
            try:
                co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
                mesh.vertices.foreach_get("co", co)
            finally:
                ev.to_mesh_clear()
            m = np.array(ev.matrix_world, dtype=np.float64)
            world = co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
            if obj.name not in out:
                out[obj.name] = np.empty((len(samples), len(world), 3))
            out[obj.name][s] = np.stack([world[:, 0], world[:, 2], -world[:, 1]], axis=1)
    names = {f"m{k}": name for k, name in enumerate(out)}
    np.savez(
        request["output"],
        meta=np.array(json.dumps({"info": info, "names": names})),
        **{k: out[n] for k, n in names.items()},
    )


def _limit_memory(limit: int | None) -> None:
    """Lower this process's address-space limit to ``limit`` bytes (never raise it)."""
    import resource

    if not limit:
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY or soft > limit:
        resource.setrlimit(
            resource.RLIMIT_AS, (limit if hard == resource.RLIM_INFINITY else min(limit, hard), hard)
        )


def main() -> None:
    try:
        request = json.loads(sys.stdin.read())
    except ValueError as exc:
        _fail(f"the request on stdin is not JSON ({exc})")
    _limit_memory(request.get("memory"))
    if request.get("limit"):  # ends itself should bonevat die before killing it (SIGALRM's default)
        signal.alarm(math.ceil(float(request["limit"])) + 10)
    try:
        {"convert": convert, "evaluate": evaluate}[request["task"]](request)
    except SystemExit:
        raise
    except BaseException as exc:
        traceback.print_exc(file=sys.stderr)  # for BONEVAT_DEBUG=1; the reader never shows it
        _fail(_reason(exc))


if __name__ == "__main__":
    main()
