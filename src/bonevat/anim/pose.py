"""Node hierarchies posed by a clip at many times at once."""

from __future__ import annotations

import numpy as np

from bonevat.anim.curves import evaluate
from bonevat.anim.transforms import compose_trs
from bonevat.model import Clip, Scene


def topological_order(scene: Scene) -> list[int]:
    """Every node after its parent."""
    order: list[int] = []
    stack = [i for i, n in enumerate(scene.nodes) if n.parent < 0][::-1]
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(scene.nodes[i].children))
    return order


def rest_world_matrices(scene: Scene) -> np.ndarray:
    """(N, 4, 4) float64 world matrices of every node in the rest pose."""
    world = np.empty((len(scene.nodes), 4, 4))
    for i in topological_order(scene):
        node = scene.nodes[i]
        world[i] = node.matrix if node.parent < 0 else world[node.parent] @ node.matrix
    return world


def animated_nodes(clip: Clip) -> set[int]:
    return {c.node for c in clip.channels}


def world_matrices(
    scene: Scene, clip: Clip | None, times: np.ndarray, nodes: list[int] | None = None
) -> np.ndarray:
    """World matrices of nodes posed by ``clip`` at ``times`` (seconds, clip-absolute).

    times : (T,) float64 → (T, N, 4, 4) float64 for every node (or only those in ``nodes`` and
    their ancestors being computed; the result still has one slot per node, others undefined).
    Nodes without channels hold their rest pose; a node's unanimated TRS components keep their
    rest values.
    """
    times = np.asarray(times, dtype=np.float64)
    count = len(times)
    by_node: dict[int, dict[str, np.ndarray]] = {}
    if clip is not None:
        for ch in clip.channels:
            by_node.setdefault(ch.node, {})[ch.path] = evaluate(ch, times)

    needed = None
    if nodes is not None:
        needed = set()
        for i in nodes:
            while i >= 0 and i not in needed:
                needed.add(i)
                i = scene.nodes[i].parent

    world = np.empty((count, len(scene.nodes), 4, 4))
    for i in topological_order(scene):
        if needed is not None and i not in needed:
            continue
        node = scene.nodes[i]
        anim = by_node.get(i)
        if anim:
            local = compose_trs(
                anim.get("translation", node.translation[None]),
                anim.get("rotation", node.rotation[None]),
                anim.get("scale", node.scale[None]),
            )
            local = np.broadcast_to(local, (count, 4, 4))
        else:
            local = node.matrix[None]
        world[:, i] = local if node.parent < 0 else world[:, node.parent] @ local
    return world
