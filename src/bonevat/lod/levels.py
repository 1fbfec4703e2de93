"""A bake's mesh LODs as levels: level k >= 1 holds every LOD-0 mesh item at that level.

Each level's meshes have the items, names, order, materials and skin encoding of LOD 0 (only fewer
vertices and triangles), so whatever loads the bake's GLB loads a LOD's GLB against the same bone
texture.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from bonevat.baked import vertex_vat_bytes
from bonevat.errors import BakeWarning, InputError
from bonevat.lod.generate import Locks, MeshLod, generate

#: ``--lod-lock`` choices: which vertices the simplifier keeps in place
LOCK_CHOICES = {
    "all": Locks(seams=True, bone_boundaries=True),
    "bones": Locks(seams=False, bone_boundaries=True),
    "seams": Locks(seams=True, bone_boundaries=False),
    "none": Locks(seams=False, bone_boundaries=False),
}


@dataclass
class LodLevel:
    """Level ``level`` (1, 2, ...): requested triangle fraction (None for an authored level),
    source ``generated`` or ``authored``, one :class:`MeshLod` per LOD-0 mesh item."""

    level: int
    requested: float | None
    source: str
    items: list[MeshLod]

    @property
    def meshes(self):
        return [m.mesh for m in self.items]

    @property
    def vertices(self) -> int:
        return sum(m.mesh.vertex_count for m in self.items)

    def file(self, name: str) -> str:
        return f"{name}_LOD{self.level}.glb"


def check_fractions(path, fractions) -> None:
    """Raise InputError unless ``fractions`` are each in (0, 1) and strictly decreasing."""
    for k, f in enumerate(fractions, 1):
        if not isinstance(f, int | float) or not 0.0 < f < 1.0:
            raise InputError(
                path, f"--lods fraction {f!r} (LOD{k}) is outside (0, 1)", "give triangle fractions of LOD 0"
            )
    for k in range(1, len(fractions)):
        if not fractions[k] < fractions[k - 1]:
            raise InputError(
                path,
                f"--lods fractions must decrease: LOD{k + 1} ({fractions[k]}) is not below "
                f"LOD{k} ({fractions[k - 1]})",
            )


def generated_levels(meshes, bound, fractions, locks: Locks) -> list[LodLevel]:
    return [
        LodLevel(k, float(f), "generated", generate(meshes, bound, f, locks))
        for k, f in enumerate(fractions, 1)
    ]


def unreached_warnings(levels: list[LodLevel], lock_name: str) -> list[BakeWarning]:
    """A warning for every generated item that stopped above its target triangle count."""
    out = []
    for lv in levels:
        if lv.source != "generated":
            continue
        for m in lv.items:
            if m.triangles > m.target_triangles:
                out.append(
                    BakeWarning(
                        "lod-unreached",
                        f"mesh '{m.mesh.name}' LOD{lv.level}: the simplifier reached {m.reached:.3f} of its "
                        f"{m.lod0_triangles:,} triangles ({m.triangles:,}), not the {lv.requested} asked "
                        f"(it keeps {LOCK_TEXT[lock_name]} in place; --lod-lock none frees them)",
                        float(m.reached - lv.requested),
                        {"mesh": m.mesh.name, "level": lv.level, "reached": m.reached},
                    )
                )
    return out


LOCK_TEXT = {
    "all": "attribute seams and bone boundaries",
    "bones": "bone boundaries",
    "seams": "attribute seams",
    "none": "only what its topology rules require",
}


def with_mesh_lods(result, fractions, lock_name: str = "all"):
    """``result`` with generated LOD levels at ``fractions`` (and their unreached warnings)."""
    if not fractions:
        return result
    bound = [m.primitives for m in result.character.meshes]
    levels = generated_levels(result.meshes, bound, fractions, LOCK_CHOICES[lock_name])
    warnings = [*result.warnings, *unreached_warnings(levels, lock_name)]
    return dataclasses.replace(result, mesh_lods=levels, warnings=warnings)


def vertex_vat_per_level(result) -> list[int]:
    """Bytes classic vertex VAT would need for LOD 0 and each level (every level its own texture)."""
    frames = sum(c.frames for c in result.clips)
    lod0 = sum(m.vertex_count for m in result.meshes)
    return [vertex_vat_bytes(lod0, frames)] + [
        vertex_vat_bytes(lv.vertices, frames) for lv in result.mesh_lods
    ]
