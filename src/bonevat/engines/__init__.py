"""Engine profiles: the skinning library in the form each engine consumes, with what the engine's
importers do to a bake built into the shader and recorded in ``bonevat.json``.

One bake serves every engine. The texture and the encoded GLB are the same bytes for all of them;
what an importer changes (the EXR stored bottom-up, v written as 1 − v, axes converted) is undone by
that engine's shader, never by a second bake. The one change no shader can undo, an older Unreal
importer's sRGB colour build merging weight bytes, gets that importer its own copy of the GLB
(:class:`MeshCopy`). An engine whose importers differ by version takes it after a colon
(``unreal:5.4``, :attr:`Engine.versioned`). :func:`emit_engines` writes ``shaders/<engine>/`` for
every engine that can hold the bake and says why it skipped the others; :func:`check_engines`
refuses, before anything is written, a bake that an engine the user named (``bonevat bake
--engine``) cannot hold. docs/engines/ has each engine's import settings.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bonevat.encode.layout import BONE_MODES
from bonevat.errors import BakeWarning, InputError


@dataclass(frozen=True)
class MeshCopy:
    """An engine's own copy of the bake's GLB, for an importer that would change the stored COLOR_0:
    written as ``shaders/<engine>/<name><suffix>.glb`` with COLOR_0 mapped by ``colors``."""

    suffix: str
    #: COLOR_0 (V, 4) as the bake stores it → the COLOR_0 to write into the copy
    colors: Callable[[np.ndarray], np.ndarray]
    #: the importer the copy is for, as ``engines[].importer`` names it
    importer: str
    #: the influence layouts that importer can hold; for another layout the copy is left out, with
    #: ``why_not`` as the note
    layouts: tuple[str, ...]
    why_not: str = ""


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
    #: a copy of the GLB for an importer the bake's own GLB does not survive (None: it serves)
    mesh_copy: MeshCopy | None = None
    #: the importer the profile (and the bake's own GLB) is for, and the engine version named,
    #: recorded in ``engines[]`` when set
    importer: str | None = None
    version: str | None = None
    #: appended to the refusal of a wide11 bake: which versions would hold it
    second_index_hint: str = ""
    #: version → this engine's profile for that version; raises ValueError naming the versions it
    #: knows (None: the engine takes no version)
    versioned: Callable[[str], Engine] | None = None

    def refusal(self, layout: str, weight_bits: int) -> str | None:
        """Why this engine cannot hold a bake of influence ``layout`` and ``weight_bits``, or None."""
        if weight_bits > self.color_bits:
            return (
                f"{self.title} keeps {self.color_bits}-bit vertex colours, so {weight_bits}-bit "
                f"weights do not survive its import: bake with --weight-bits {self.color_bits}"
            )
        if layout == "wide11" and self.second_index_set is None:
            hint = f"; {self.second_index_hint}" if self.second_index_hint else ""
            return (
                f"{self.title}'s glTF import does not carry TEXCOORD_2 into the vertex shader, which "
                f"skeletons over 128 bones need{hint}"
            )
        return None

    def copies(self, layout: str) -> bool:
        """Whether the profile writes its :attr:`mesh_copy` for a bake of influence ``layout``."""
        return self.mesh_copy is not None and layout in self.mesh_copy.layouts

    def record(self, meta: dict, files: list[str]) -> dict:
        """This engine's entry in the ``engines`` list of bonevat.json."""
        importers = [self.importer] if self.importer else []
        if self.copies(meta["meshes"]["influences"]["layout"]) and self.mesh_copy.importer not in importers:
            importers.append(self.mesh_copy.importer)
        extra = {"importer": "+".join(importers)} if importers else {}
        if self.version:
            extra["version"] = self.version
        return {
            "name": self.name,
            "files": files,
            "row_origin": self.row_origin,
            "uv_v": self.uv_v,
            "color_bits": self.color_bits,
            "uv_storage": self.uv_storage,
            "second_index_set": self.second_index_set,
            "texture_format": self.texture_format[meta["precision"]],
            **extra,
        }


def _registry() -> dict[str, Engine]:
    from bonevat.engines import godot, unity, unreal, web

    return {e.name: e for e in (unreal.ENGINE, unity.ENGINE, godot.ENGINE, web.THREE, web.BABYLON, web.WGPU)}


def engine_names() -> tuple[str, ...]:
    return tuple(_registry())


def resolve_engines(names, path) -> dict[str, Engine]:
    """``--engine`` names (``unreal``, ``unreal:5.4``) → {engine name: its profile}, in the
    registry's order; raise InputError (naming ``path``) for an unknown engine or version, or an
    engine named twice."""
    engines = _registry()
    chosen: dict[str, tuple[str, Engine]] = {}
    for spec in names:
        name, _, version = spec.partition(":")
        engine = engines.get(name)
        if engine is None:
            raise InputError(path, f"unknown engine '{name}'", f"engines: {', '.join(engines)}")
        if name in chosen:
            raise InputError(path, f"engine '{name}' named twice ({chosen[name][0]}, {spec})", "name it once")
        if version:
            if engine.versioned is None:
                problem = f"--engine {spec}: {engine.title} takes no version"
                raise InputError(path, problem, f"name it as {name}")
            try:
                engine = engine.versioned(version)
            except ValueError as exc:
                raise InputError(path, f"--engine {spec}: {exc}") from None
        chosen[name] = (spec, engine)
    return {n: chosen[n][1] for n in engines if n in chosen}


def _copy_notes(engines, layout: str) -> list[BakeWarning]:
    return [
        BakeWarning(
            "engine-copy-skipped",
            f"no {e.title} copy of the GLB for its {e.mesh_copy.importer} importer: {e.mesh_copy.why_not}",
            loss=False,
        )
        for e in engines
        if e.mesh_copy is not None and not e.copies(layout)
    ]


def check_engines(names, layout: str, weight_bits: int, mode: str, path) -> list[BakeWarning]:
    """Before a bake samples anything: raise InputError (naming ``path``) if an engine in ``names``
    cannot hold it (or is not known, in name or version); return the notes to print: the engines
    left out when ``names`` is None (every engine), else the import settings that would destroy the
    bake in each named engine; and any importer's copy of the GLB the layout leaves out."""
    if names is None:
        if mode not in BONE_MODES:
            return []
        engines = _registry()
        skipped = [(e, e.refusal(layout, weight_bits)) for e in engines.values()]
        notes = [
            BakeWarning("engine-skipped", f"no {e.title} shaders: {why}", loss=False)
            for e, why in skipped
            if why
        ]
        return notes + _copy_notes([e for e, why in skipped if not why], layout)
    engines = resolve_engines(names, path)
    if mode not in BONE_MODES:
        raise InputError(
            path, f"--mode {mode} bakes no skinning shaders, so no engine profile", "leave out --engine"
        )
    for name, engine in engines.items():
        why = engine.refusal(layout, weight_bits)
        if why:
            raise InputError(path, why, f"or leave {name} out of --engine")
    return _copy_notes(engines.values(), layout) + [
        BakeWarning("engine-import", f"{e.title} import: {rule}", loss=False)
        for e in engines.values()
        for rule in e.import_rules
    ]


def emit_engines(meta: dict, shader_folder: str | Path, names=None, write_mesh=None) -> dict:
    """Write ``shaders/<engine>/`` for each engine in ``names`` (``--engine`` names, versions
    included; default: all) that can hold the bake.

    ``write_mesh(path, colors)`` writes the bake's GLB with COLOR_0 mapped by ``colors``, for an
    importer that needs its own copy (:class:`MeshCopy`).

    Returns the ``engines`` list of bonevat.json: each engine's files and conventions, or why it
    was left out.
    """
    folder = Path(shader_folder)
    engines = _registry() if names is None else resolve_engines(names, folder)
    block: list[dict] = []
    inf = meta["meshes"]["influences"]
    for name, engine in engines.items():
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
        if engine.copies(inf["layout"]) and write_mesh is not None:
            file_name = f"{meta['name']}{engine.mesh_copy.suffix}.glb"
            write_mesh(folder / name / file_name, engine.mesh_copy.colors)
            written.append(f"{folder.name}/{name}/{file_name}")
        block.append(engine.record(meta, written + [f"{folder.name}/{f}" for f in engine.shared]))
    return block
