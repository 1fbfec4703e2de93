"""``bonevat inspect``: what a source holds and what baking it would lose, without writing."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from bonevat.encode.skin import InfluenceStats, influence_warnings, merge_stats, strongest_influences
from bonevat.errors import BakeWarning
from bonevat.io.sources import read_source
from bonevat.lod.authored import AuthoredLods, split_authored
from bonevat.report import influence_lines, skeleton_tree
from bonevat.rig import Character, build_character
from bonevat.tolerances import DEFAULT


@dataclass
class Inspection:
    character: Character
    stats: InfluenceStats
    warnings: list[BakeWarning]
    #: the authored mesh LODs the bake takes out of LOD 0 (:mod:`bonevat.lod.authored`), or None
    lods: AuthoredLods | None = None


def inspect_file(path: str | Path) -> Inspection:
    """Read ``path`` and gather what ``bonevat inspect`` prints."""
    character, lods = split_authored(build_character(read_source(path)), single_source=True)
    stats = merge_stats(
        [
            (strongest_influences(bp.bones, bp.weights)[2], mesh.rigid)
            for mesh in character.meshes
            for bp in mesh.primitives
        ]
    )
    warnings = list(character.warnings) + influence_warnings(stats, DEFAULT)
    return Inspection(character, stats, warnings, lods)


def inspection_text(ins: Inspection) -> str:
    ch = ins.character
    sk = ch.skeleton
    lines = [f"{ch.scene.path}"]
    if ch.scene.source_info:  # what a USD / FBX / .blend reader recorded: format, units, axes
        lines.append("source: " + ", ".join(f"{k} {v}" for k, v in ch.scene.source_info.items()))
    lines.append(f"skeleton: {sk.count} bones")
    lines += ["  " + s for s in skeleton_tree(sk.names, sk.parents)]
    lines.append(f"clips: {len(ch.scene.clips)}")
    for c in ch.scene.clips:
        kinds = sorted({x.interpolation for x in c.channels})
        lines.append(f"  {c.name:<20} {c.duration:7.3f} s  {len(c.channels)} channels  {'/'.join(kinds)}")
    lines.append(f"meshes: {len(ch.meshes)}, {sum(m.vertex_count for m in ch.meshes):,} vertices")
    for m in ch.meshes:
        lines.append(
            f"  {m.name:<20} {m.vertex_count:>7,} vertices  {len(m.primitives)} primitives"
            f"{'  rigid' if m.rigid else ''}"
        )
    if ins.lods is not None:
        lines.append(f"mesh LODs: {len(ins.lods.levels)} authored ({' and '.join(ins.lods.how)})")
        for k, level in enumerate(ins.lods.levels, 1):
            names = ", ".join(f"{ch.meshes[i].name} ← {m.name}" for i, m in sorted(level.items()))
            lines.append(f"  LOD{k}: {names}")
    lines += influence_lines(ins.stats)
    lines.append(f"warnings: {len(ins.warnings)}")
    lines += [f"  {w.message}" for w in ins.warnings]
    return "\n".join(lines)
