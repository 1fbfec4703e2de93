"""Authored mesh LODs: levels the source already holds, taken out of LOD 0 and baked beside it.

Two ways a source marks them (docs/lods.md):

- glTF ``MSFT_lod``: a node's ``extensions.MSFT_lod.ids`` lists its lower LOD nodes, LOD 1 first;
- names: a node (or its mesh) named with a LOD marker, ``Body_LOD1``, ``Body_lod1``, ``Body_LOD_1``,
  ``Body.LOD1``, ``Body-LOD1`` or ``LOD1_Body`` (case-insensitive), is level 1 of the mesh item
  named ``Body`` (or ``Body_LOD0``); a name without a marker, or with ``LOD0``, is LOD 0.

An authored LOD must be bound as its LOD 0 is: skinned to bones of the skeleton LOD 0's skins
make (or, for a rigid part, rigid too). Anything else is refused in one line.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

from bonevat.errors import InputError
from bonevat.rig import BoundMesh, Character, _scene_nodes

#: ``<base><sep>LOD[_]<k>`` or ``LOD[_]<k><sep><base>``; sep one of ``_ . - space``
_SUFFIX = re.compile(r"^(?P<base>.+?)[_.\- ]LOD_?(?P<k>\d+)$", re.IGNORECASE)
_PREFIX = re.compile(r"^LOD_?(?P<k>\d+)[_.\- ](?P<base>.+)$", re.IGNORECASE)


def lod_name(name: str) -> tuple[str, int]:
    """(base name, level) of a mesh or node name: ``Body_LOD2`` → ("Body", 2), ``Body`` → ("Body", 0)."""
    for pattern in (_SUFFIX, _PREFIX):
        m = pattern.match(name)
        if m:
            return m["base"], int(m["k"])
    return name, 0


@dataclass
class AuthoredLods:
    """levels[k - 1] : {LOD-0 item index: the bound mesh of level k}; how : "MSFT_lod" and/or "names"."""

    levels: list[dict[int, BoundMesh]]
    how: list[str]


def split_authored(character: Character, single_source: bool) -> tuple[Character, AuthoredLods | None]:
    """``character`` without its authored LOD meshes, and those meshes by level and LOD-0 item
    (None, and ``character`` itself, when it has none). Only a single source's LODs are read."""
    if not single_source:
        return character, None
    scene = character.scene
    path = scene.path
    level_of: dict[int, tuple[int, int]] = {}  # node → (LOD-0 node, level)
    for base, ids in scene.lod_nodes.items():
        for k, node in enumerate(ids, 1):
            level_of[node] = (base, k)
    by_node = {m.node: m for m in character.meshes}
    marked = {
        i for i in _scene_nodes(scene) if scene.nodes[i].mesh is not None and marked_name(scene, i)[1] > 0
    }
    marked -= set(level_of)
    if not level_of and not marked:
        return character, None
    check_all_bound(character, set(level_of) | marked)
    named = {node: marked_name(scene, node) for node in marked}

    lod0 = [m for m in character.meshes if m.node not in level_of and m.node not in named]
    index_of_node = {m.node: i for i, m in enumerate(lod0)}
    index_of_name: dict[str, int] = {}
    for i, m in enumerate(lod0):
        index_of_name.setdefault(marked_name(scene, m.node)[0], i)
        index_of_name.setdefault(m.name, i)
    levels: list[dict[int, BoundMesh]] = []

    def put(k: int, item: int, mesh: BoundMesh) -> None:
        while len(levels) < k:
            levels.append({})
        if item in levels[k - 1]:
            raise InputError(path, f"mesh '{lod0[item].name}' has two authored LOD{k}s")
        levels[k - 1][item] = mesh

    for node, (base, k) in level_of.items():
        if node not in by_node:
            continue  # its MSFT_lod level has no mesh: check_all_bound refused an unbound one
        if base not in index_of_node:
            raise InputError(
                path, f"node '{scene.nodes[base].name}' lists MSFT_lod levels but has no bound mesh"
            )
        put(k, index_of_node[base], by_node[node])
    for node, (base, k) in named.items():
        if base not in index_of_name:
            raise InputError(
                path,
                f"mesh '{by_node[node].name}' is named as LOD{k} of '{base}', but no mesh '{base}' "
                f"(or '{base}_LOD0') is bound",
            )
        put(k, index_of_name[base], by_node[node])
    skeleton = set().union(*(_skin_bones(scene, m.node) or set() for m in lod0))
    for k, level in enumerate(levels, 1):
        if not level:
            raise InputError(path, f"has authored LODs up to LOD{len(levels)} but none at LOD{k}")
        for item, mesh in level.items():
            check_same_binding(scene, skeleton, lod0[item], mesh, k)
    how = (["MSFT_lod"] if level_of else []) + (["names"] if named else [])
    return dataclasses.replace(character, meshes=lod0), AuthoredLods(levels, how)


def marked_name(scene, node: int) -> tuple[str, int]:
    """The LOD marker of a node's name, else of its mesh's name."""
    n = scene.nodes[node]
    base, k = lod_name(n.name)
    if k == 0 and n.mesh is not None and 0 <= n.mesh < len(scene.meshes):
        mbase, mk = lod_name(scene.meshes[n.mesh].name or "")
        if mk > 0:
            return mbase, mk
    return base, k


def check_all_bound(character: Character, nodes: set[int]) -> None:
    """Refuse a LOD node with a mesh that the character did not bind (neither skinned nor below a joint)."""
    bound = {m.node for m in character.meshes}
    for node in sorted(nodes):
        n = character.scene.nodes[node]
        if n.mesh is not None and node not in bound:
            raise InputError(
                character.scene.path,
                f"authored LOD '{n.name}' is not bound to the skeleton (neither skinned nor below a joint)",
            )


def _skin_bones(scene, node: int) -> set[str] | None:
    """Names of the joints of a node's skin, or None for a rigid part."""
    skin = scene.nodes[node].skin
    if skin is None:
        return None
    return {scene.nodes[int(j)].name for j in scene.skins[skin].joints}


def check_same_binding(scene, skeleton: set[str], lod0: BoundMesh, lod: BoundMesh, k: int) -> None:
    """Refuse an authored LOD not bound as its LOD 0: rigid where LOD 0 is skinned (or the other
    way), a skin with joints that LOD 0's skins (``skeleton``, joint names) do not have, or another
    skin than LOD 0's."""
    path = scene.path
    if lod.rigid != lod0.rigid:
        kind = ("rigid", "skinned") if lod.rigid else ("skinned", "rigid")
        raise InputError(
            path, f"authored LOD{k} '{lod.name}' is {kind[0]} where its LOD 0 '{lod0.name}' is {kind[1]}"
        )
    if lod.rigid:
        return
    extra = sorted((_skin_bones(scene, lod.node) or set()) - skeleton)
    if extra:
        shown = ", ".join(f"'{j}'" for j in extra[:5]) + (
            f" and {len(extra) - 5} more" if len(extra) > 5 else ""
        )
        raise InputError(
            path,
            f"authored LOD{k} '{lod.name}' is bound to bones the skeleton does not have: {shown}",
            "bind it to the skeleton of its LOD 0",
        )
    s0, s1 = scene.nodes[lod0.node].skin, scene.nodes[lod.node].skin
    if s0 != s1:
        raise InputError(
            path,
            f"authored LOD{k} '{lod.name}' has another skin (skin {s1}) than its LOD 0 "
            f"'{lod0.name}' (skin {s0})",
            "skin every LOD of a mesh with the same skin",
        )
