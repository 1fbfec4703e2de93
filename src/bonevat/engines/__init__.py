"""Engine profiles: the skinning library in the form each engine consumes, with what the engine's
importers do to a bake built into the shader and recorded in ``bonevat.json``.

One bake serves every engine. The texture and the encoded GLB are the same bytes for all of them;
what an importer changes (the EXR stored bottom-up, v written as 1 − v, axes converted) is undone by
that engine's shader, never by a second bake. The one change no shader can undo, Unreal's sRGB
colour build merging weight bytes, gets that engine its own copy of the GLB
(:attr:`Engine.mesh_colors`). :func:`emit_engines` writes ``shaders/<engine>/`` for every engine
that can hold the bake and says why it skipped the others;
:func:`check_engines` refuses, before anything is written, a bake that an engine the user named
(``bonevat bake --engine``) cannot hold. docs/engines/ has each engine's import settings.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bonevat.encode.layout import BONE_MODES
from bonevat.errors import BakeWarning, InputError


@dataclass(frozen=True)
class Engine:
    """What one engine's import does to a bake, and how its shader undoes it."""

    name: str
    title: str
    #: where the engine puts the EXR's first scanline: "top" (texel row 0) or "bottom" (row H − 1)
    row_origin: str
    #: "kept", or "flipped" where the mesh importer writes 1 − v for every TEXCOORD_n
    uv_v: str
    #: the widest vertex colour the engine's mesh import keeps, in bits per channel
    color_bits: int
    #: how the engine's import stores the index UVs, and why that keeps integers ≤ 2047 exact
    uv_storage: str
    #: where TEXCOORD_2 reaches the vertex shader (wide11 bakes, > 128 bones), or None
    second_index_set: str | None
    #: the import setting of the bone texture that keeps each precision exact
    texture_format: dict[str, str]
    #: the import settings the bake needs, each with what the wrong one destroys; printed when the
    #: user names the engine
    import_rules: tuple[str, ...]
    #: the files of the profile: meta → {file name: text}, or files already in shaders/ (web)
    files: Callable[[dict], dict[str, str]]
    #: files of the shared shaders/ folder the profile uses as they are
    shared: tuple[str, ...] = field(default=())
    #: COLOR_0 (V, 4) as the bake stores it → the COLOR_0 to write into an engine's own copy of the
    #: GLB, for an engine whose import would change the stored colours (None: the bake's GLB serves)
    mesh_colors: Callable[[np.ndarray], np.ndarray] | None = None

    def refusal(self, layout: str, weight_bits: int) -> str | None:
        """Why this engine cannot hold a bake of influence ``layout`` and ``weight_bits``, or None."""
        if weight_bits > self.color_bits:
            return (
                f"{self.title} keeps {self.color_bits}-bit vertex colours, so {weight_bits}-bit "
                f"weights do not survive its import: bake with --weight-bits {self.color_bits}"
            )
        if layout == "wide11" and self.second_index_set is None:
            return (
                f"{self.title}'s glTF import does not carry TEXCOORD_2 into the vertex shader, which "
                "skeletons over 128 bones need"
            )
        return None

    def record(self, meta: dict, files: list[str]) -> dict:
        """This engine's entry in the ``engines`` list of bonevat.json."""
        return {
            "name": self.name,
            "files": files,
            "row_origin": self.row_origin,
            "uv_v": self.uv_v,
            "color_bits": self.color_bits,
            "uv_storage": self.uv_storage,
            "second_index_set": self.second_index_set,
            "texture_format": self.texture_format[meta["precision"]],
        }


def _registry() -> dict[str, Engine]:
    from bonevat.engines import godot, unity, unreal, web

    return {e.name: e for e in (unreal.ENGINE, unity.ENGINE, godot.ENGINE, web.THREE, web.WGPU)}


def engine_names() -> tuple[str, ...]:
    return tuple(_registry())


def check_engines(names, layout: str, weight_bits: int, mode: str, path) -> list[BakeWarning]:
    """Before a bake samples anything: raise InputError (naming ``path``) if an engine in ``names``
    cannot hold it; return the notes to print: the engines left out when ``names`` is None (every
    engine), else the import settings that would destroy the bake in each named engine."""
    engines = _registry()
    if names is None:
        if mode not in BONE_MODES:
            return []
        skipped = [(e, e.refusal(layout, weight_bits)) for e in engines.values()]
        return [
            BakeWarning("engine-skipped", f"no {e.title} shaders: {why}", loss=False)
            for e, why in skipped
            if why
        ]
    unknown = [n for n in names if n not in engines]
    if unknown:
        raise InputError(path, f"unknown engine '{unknown[0]}'", f"engines: {', '.join(engines)}")
    if mode not in BONE_MODES:
        raise InputError(
            path, f"--mode {mode} bakes no skinning shaders, so no engine profile", "leave out --engine"
        )
    for name in names:
        why = engines[name].refusal(layout, weight_bits)
        if why:
            raise InputError(path, why, f"or leave {name} out of --engine")
    return [
        BakeWarning("engine-import", f"{engines[n].title} import: {rule}", loss=False)
        for n in names
        for rule in engines[n].import_rules
    ]


def emit_engines(meta: dict, shader_folder: str | Path, names=None, write_mesh=None) -> dict:
    """Write ``shaders/<engine>/`` for each engine in ``names`` (default: all) that can hold the bake.

    ``write_mesh(path, colors)`` writes the bake's GLB with COLOR_0 mapped by ``colors``, for an
    engine that needs its own copy (:attr:`Engine.mesh_colors`).

    Returns the ``engines`` list of bonevat.json: each engine's files and conventions, or why it
    was left out.
    """
    folder = Path(shader_folder)
    block: list[dict] = []
    for name, engine in _registry().items():
        if names is not None and name not in names:
            continue
        inf = meta["meshes"]["influences"]
        why = engine.refusal(inf["layout"], inf["weight_bits"])
        if why:
            block.append({"name": name, "files": [], "refused": why})
            continue
        written = []
        for file_name, text in engine.files(meta).items():
            target = folder / name / file_name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text)
            written.append(f"{folder.name}/{name}/{file_name}")
        if engine.mesh_colors is not None and write_mesh is not None:
            file_name = f"{meta['name']}.glb"
            write_mesh(folder / name / file_name, engine.mesh_colors)
            written.append(f"{folder.name}/{name}/{file_name}")
        block.append(engine.record(meta, written + [f"{folder.name}/{f}" for f in engine.shared]))
    return block
