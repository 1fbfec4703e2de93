"""Stage 1: the options checked, the sources read into one character, the clips picked."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from bonevat.baked import PRECISIONS, BakeOptions
from bonevat.combine import combine
from bonevat.encode.layout import IMPLEMENTED_MODES, InfluenceLayout, influence_layout_for
from bonevat.engines import check_engines
from bonevat.errors import BakeWarning, InputError
from bonevat.lod.authored import AuthoredLods, split_authored
from bonevat.model import Clip
from bonevat.rig import Character
from bonevat.rootmotion import ROOT_MOTION_MODES


@dataclass
class Inputs:
    """The character to bake, its clips in bake order, its influence layout, and the warnings
    reading them raised (a rebind, engine profiles that cannot hold the bake)."""

    character: Character
    clips: list[Clip]
    influences: InfluenceLayout
    warnings: list[BakeWarning]
    #: the source's authored mesh LODs (:mod:`bonevat.lod.authored`), taken out of ``character``
    authored: AuthoredLods | None = None

    @property
    def path(self):
        return self.character.scene.path


def check_options(source: str | Path, options: BakeOptions) -> None:
    """Raise InputError, naming ``source``, for an option no bake can honour."""
    if options.mode not in IMPLEMENTED_MODES:
        raise InputError(
            source, f"mode '{options.mode}' is not available yet", f"modes: {', '.join(IMPLEMENTED_MODES)}"
        )
    if options.precision not in PRECISIONS:
        raise InputError(source, f"unknown precision '{options.precision}'", "use half, float or auto")
    if options.fps is not None and not options.fps > 0:
        raise InputError(source, f"fps must be positive, not {options.fps}")
    if options.root_motion not in ROOT_MOTION_MODES:
        raise InputError(source, f"unknown root motion '{options.root_motion}'", "use auto, keep or extract")
    if options.weight_bits not in (8, 16):
        raise InputError(source, f"weights are stored in 8 or 16 bits, not {options.weight_bits}")
    if options.lods:
        from bonevat.lod.levels import LOCK_CHOICES, check_fractions

        check_fractions(source, options.lods)
        if options.mode == "vertex":
            raise InputError(source, "--lods needs a bone mode (lbs, matrix or dqs), not --mode vertex")
        if options.lod_lock not in LOCK_CHOICES:
            raise InputError(
                source, f"unknown --lod-lock '{options.lod_lock}'", f"use {', '.join(LOCK_CHOICES)}"
            )


def read_inputs(sources: Sequence[str | Path], options: BakeOptions) -> Inputs:
    """Check the options, read and combine ``sources`` (:mod:`bonevat.combine`)."""
    if not sources:
        raise InputError("bake", "no source given")
    check_options(sources[0], options)
    character = combine(sources, rebind=options.rebind, tol=options.tolerances)
    path = character.scene.path
    character, authored = split_authored(character, single_source=len(sources) == 1)
    if authored is not None and options.lods:
        raise InputError(
            path, f"holds authored mesh LODs ({' and '.join(authored.how)}); --lods would replace them",
            "bake without --lods to take them, or remove them from the source",
        )  # fmt: skip
    if authored is not None and options.mode == "vertex":
        raise InputError(path, "holds authored mesh LODs, which need a bone mode (lbs, matrix or dqs)")
    warnings = list(character.warnings)
    clips = select_clips(character, options.clips)
    try:
        influences = influence_layout_for(character.skeleton.count)
    except ValueError as exc:
        raise InputError(path, str(exc)) from None
    warnings += check_engines(options.engines, influences.name, options.weight_bits, options.mode, path)
    return Inputs(character, clips, influences, warnings, authored)


def select_clips(character: Character, names: tuple[str, ...] | None) -> list[Clip]:
    """The clips to bake: every clip, or those ``names`` lists (each once, in that order)."""
    clips = character.scene.clips
    path = character.scene.path
    if not clips:
        raise InputError(path, "has no animation to bake", "bonevat bakes skinned meshes with clips")
    if names is None:
        return clips
    by_name = {c.name: c for c in clips}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise InputError(
            path, f"has no clip named {', '.join(map(repr, missing))}", f"clips are: {', '.join(by_name)}"
        )
    return [by_name[n] for n in dict.fromkeys(names)]
