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
from bonevat.lod.generate import Locks, MeshLod, generate, triangle_count

#: ``--lod-lock`` choices: which vertices the simplifier keeps in place
LOCK_CHOICES = {
    "all": Locks(seams=True, bone_boundaries=True),
    "bones": Locks(seams=False, bone_boundaries=True),
    "seams": Locks(seams=True, bone_boundaries=False),
    "none": Locks(seams=False, bone_boundaries=False),
    # every lock while the target allows, then seams only, then none: boundaries collapse last
    "soft": (Locks(), Locks(seams=True, bone_boundaries=False), Locks(seams=False, bone_boundaries=False)),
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


def generated_levels(meshes, bound, fractions, locks) -> list[LodLevel]:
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
                        f"({STOP_REASON[lock_name]})",
                        float(m.reached - lv.requested),
                        {"mesh": m.mesh.name, "level": lv.level, "reached": m.reached},
                    )
                )
    return out


#: why a generated LOD stopped above its target, by ``--lod-lock``
STOP_REASON = {
    "all": "it keeps attribute seams and bone boundaries in place; --lod-lock soft lets them go last",
    "bones": "it keeps bone boundaries in place; --lod-lock soft lets them go last",
    "seams": "it keeps attribute seams in place; --lod-lock soft lets them go last",
    "none": "nothing locked: meshoptimizer collapses seams and borders only along themselves",
    "soft": "every lock released: meshoptimizer collapses seams and borders only along themselves",
}


def with_mesh_lods(result, fractions, lock_name: str = "soft"):
    """``result`` with generated LOD levels at ``fractions`` (and their unreached warnings)."""
    if not fractions:
        return result
    bound = [m.primitives for m in result.character.meshes]
    levels = generated_levels(result.meshes, bound, fractions, LOCK_CHOICES[lock_name])
    warnings = [*result.warnings, *unreached_warnings(levels, lock_name)]
    return dataclasses.replace(result, mesh_lods=levels, warnings=warnings)


def with_authored_lods(result, authored, poses_for_weights):
    """``result`` with the source's authored levels, each mesh encoded as LOD 0's are (same
    layout, weight bits, rounding for the same sampled poses) and named as its LOD-0 item. An item
    without an authored mesh at a level keeps its mesh of the level above."""
    from bonevat.stages.skins import encode_meshes

    character = result.character
    previous = []
    for m in result.meshes:
        tris = sum(triangle_count(p) for p in m.primitives)
        previous.append(MeshLod(m, [], tris, tris, tris))
    levels = []
    for k, level in enumerate(authored.levels, 1):
        order = sorted(level)
        bound = dataclasses.replace(character, meshes=[level[i] for i in order])
        encoded, _, _ = encode_meshes(bound, result.influences, result.options.weight_bits, poses_for_weights)
        items = list(previous)
        for i, mesh in zip(order, encoded, strict=True):
            mesh = dataclasses.replace(mesh, name=result.meshes[i].name)
            tris = sum(triangle_count(p) for p in mesh.primitives)
            items[i] = MeshLod(mesh, [], tris, previous[i].lod0_triangles, tris)
        levels.append(LodLevel(k, None, "authored", items))
        previous = items
    return dataclasses.replace(result, mesh_lods=levels)


def vertex_vat_per_level(result) -> list[int]:
    """Bytes classic vertex VAT would need for LOD 0 and each level (every level its own texture)."""
    frames = sum(c.frames for c in result.clips)
    lod0 = sum(m.vertex_count for m in result.meshes)
    return [vertex_vat_bytes(lod0, frames)] + [
        vertex_vat_bytes(lv.vertices, frames) for lv in result.mesh_lods
    ]
