"""Node hierarchies posed by a clip at many times at once."""

from __future__ import annotations

import weakref

import numpy as np

from bonevat.anim.curves import evaluate, evaluate_channels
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


# --------------------------------------------------------------------------------------------
# The same poses, vectorised: every node of a level of the hierarchy, every frame, at once.
#
# Transforms travel component-major: an array (R, 4, N, T) holds N nodes' matrices at T times,
# element [i, j, n, t] being row i, column j, so that every operation runs over long contiguous
# rows of numbers. R = 3 is an affine matrix whose last row is exactly (0, 0, 0, 1) and is not
# stored; R = 4 stores it (a node matrix or inverse bind matrix that is affine only to a tolerance).


def affine_product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """p · q of component-major stacks p (Rp, 4, ...), q (Rq, 4, ...) (trailing axes broadcast)
    → (R, 4, ...), R = 4 if either stores its last row, else 3."""
    rp, rq = len(p), len(q)
    shape = np.broadcast_shapes(p.shape[2:], q.shape[2:])
    out = np.empty((4 if 4 in (rp, rq) else 3, 4, *shape))
    tmp = np.empty((4, *shape))
    for i in range(rp):  # one row of the product at a time: numpy runs these fastest
        row, pi = out[i], p[i]
        np.multiply(pi[0], q[0], out=row)
        for k in range(1, rq):
            np.multiply(pi[k], q[k], out=tmp)
            row += tmp
        if rq == 3:  # q's last row is (0, 0, 0, 1)
            row[3] += pi[3]
    if rp == 3 and rq == 4:  # p's last row is (0, 0, 0, 1)
        out[3] = q[3]
    return out


def to_components(m: np.ndarray) -> np.ndarray:
    """(..., 4, 4) matrices → component-major (R, 4, ...), R = 3 when every last row is exactly
    (0, 0, 0, 1)."""
    rows = 3 if np.all(m[..., 3, :] == (0.0, 0.0, 0.0, 1.0)) else 4
    return np.moveaxis(m[..., :rows, :], (-2, -1), (0, 1))


def compose_components(t: np.ndarray, r: np.ndarray, s: np.ndarray | None) -> np.ndarray:
    """t (3, ...), r (4, ...) xyzw, s (3, ...) or None for unit scale → (3, 4, ...) T · R · S,
    as :func:`~bonevat.anim.transforms.compose_trs` computes it (rotation normalised first)."""
    n = np.sqrt(((r[0] * r[0] + r[1] * r[1]) + r[2] * r[2]) + r[3] * r[3])  # np.linalg.norm's order
    x, y, z, w = r / np.where(n > 0.0, n, 1.0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.empty((3, 4, *np.broadcast_shapes(t.shape[1:], r.shape[1:])))
    # written in place: 1 − 2 (a + b) as −2 (a + b) + 1 and 2 (a ± b), the same roundings
    for (i, j), (a, b, op) in {
        (0, 0): (yy, zz, None),
        (1, 1): (xx, zz, None),
        (2, 2): (xx, yy, None),
        (0, 1): (xy, wz, np.subtract),
        (0, 2): (xz, wy, np.add),
        (1, 0): (xy, wz, np.add),
        (1, 2): (yz, wx, np.subtract),
        (2, 0): (xz, wy, np.subtract),
        (2, 1): (yz, wx, np.add),
    }.items():
        e = m[i, j]
        if op is None:
            np.add(a, b, out=e)
            e *= -2.0
            e += 1.0
        else:
            op(a, b, out=e)
            e *= 2.0
    if s is not None:
        m[:, :3] *= s[None]
    m[:, 3] = t
    return m


class PosePlan:
    """Which nodes a pose of ``nodes`` needs (they and their ancestors), level by level from the
    roots, each level's parents as positions in the level above: what every clip's pose of the
    same scene shares."""

    def __init__(self, scene: Scene, nodes: list[int]):
        parent = [n.parent for n in scene.nodes]
        needed: set[int] = set()
        for i in nodes:
            while i >= 0 and i not in needed:
                needed.add(i)
                i = parent[i]
        depth: dict[int, int] = {}
        for i in topological_order(scene):
            if i in needed:
                depth[i] = 0 if parent[i] < 0 else depth[parent[i]] + 1
        by_level: list[list[int]] = [[] for _ in range(max(depth.values(), default=-1) + 1)]
        for i, d in depth.items():
            by_level[d].append(i)
        #: node indices of each level, and for each node the position of its parent in the level above
        self.levels = by_level
        pos = {i: p for level in by_level for p, i in enumerate(level)}
        self.parents = [
            np.array([pos.get(parent[i], -1) for i in level], dtype=np.int64) for level in by_level
        ]
        self.position = {i: (d, pos[i]) for i, d in depth.items()}
        rest = [to_components(np.stack([scene.nodes[i].matrix for i in level])) for level in by_level]
        #: rest local matrices of each level, (R, 4, n, 1)
        self.rest = [r[..., None] for r in rest]
        #: each needed node's rest translation, rotation and scale, (W, N) in ``self.index`` order
        self.index = {i: k for k, i in enumerate(depth)}
        #: what users of the plan derive from it once (see :func:`bonevat.sample.sample_deltas`)
        self.cache: dict = {}
        self.rest_trs = {
            path: np.array([getattr(scene.nodes[i], path) for i in depth], dtype=np.float64).T
            for path in ("translation", "rotation", "scale")
        }


#: PosePlans of recent scenes, by id(scene): (a weak reference to the scene, nodes, plan)
_PLANS: dict[int, tuple] = {}


def pose_plan(scene: Scene, nodes) -> PosePlan:
    """The :class:`PosePlan` of ``nodes`` in ``scene``, made once per scene and node list (a scene
    is not changed once read)."""
    key = np.asarray(nodes, dtype=np.int64).tobytes()
    hit = _PLANS.get(id(scene))
    if hit is not None and hit[0]() is scene and hit[1] == key:
        return hit[2]
    plan = PosePlan(scene, [int(n) for n in nodes])
    if len(_PLANS) > 16:
        _PLANS.clear()
    _PLANS[id(scene)] = (weakref.ref(scene), key, plan)
    return plan


def pose_levels(scene: Scene, clip: Clip | None, times: np.ndarray, plan: PosePlan) -> list[np.ndarray]:
    """World matrices of the plan's nodes posed by ``clip`` at ``times``: per level (R, 4, n, T)
    (or (R, 4, n, 1) where a level is not animated at all), as :func:`world_matrices` computes them
    to float64 rounding."""
    return world_levels(local_levels(scene, clip, times, plan), plan)


def local_levels(scene: Scene, clip: Clip | None, times: np.ndarray, plan: PosePlan) -> list[np.ndarray]:
    """Local matrices of the plan's nodes posed by ``clip`` at ``times``, per level (R, 4, n, T)
    (or the rest matrices (R, 4, n, 1) of a level with no animated node)."""
    times = np.asarray(times, dtype=np.float64)
    count = len(times)
    local = _animated_locals(scene, clip, times, plan)
    out: list[np.ndarray] = []
    for d, nodes in enumerate(plan.levels):
        rest = plan.rest[d]
        animated = local.get(d)
        if animated is None:
            lvl = rest
        else:
            rows, matrices = animated
            if len(rows) == len(nodes) and len(rest) == 3:
                lvl = matrices
            else:
                lvl = np.empty((len(rest), 4, len(nodes), count))
                lvl[...] = rest
                lvl[:3, :, rows] = matrices
                if len(rest) == 4:  # an animated node's matrix is affine exactly
                    # lvl[3] first: ``lvl[3, :, rows]`` would put the rows' axis in front (numpy
                    # moves the axes of advanced indices a slice separates to the front)
                    lvl[3][:, rows] = np.array([0.0, 0.0, 0.0, 1.0])[:, None, None]
        out.append(lvl)
    return out


def world_levels(local: list[np.ndarray], plan: PosePlan, frames: slice = slice(None)) -> list[np.ndarray]:
    """World matrices per level from :func:`local_levels`' output, at ``frames`` of its times."""
    world: list[np.ndarray] = []
    for d, lvl in enumerate(local):
        lvl = lvl if lvl.shape[-1] == 1 else lvl[..., frames]
        world.append(lvl if d == 0 else affine_product(world[d - 1][:, :, plan.parents[d]], lvl))
    return world


def _animated_locals(scene: Scene, clip: Clip | None, times: np.ndarray, plan: PosePlan) -> dict:
    """{level: (positions in the level, (3, 4, n, T) local matrices)} of the plan's animated nodes."""
    if clip is None:
        return {}
    channels = [c for c in clip.channels if c.node in plan.position]
    if not channels:
        return {}
    nodes = sorted({c.node for c in channels}, key=plan.position.get)
    slot = {n: i for i, n in enumerate(nodes)}
    count, n = len(times), len(nodes)
    trs = {
        "translation": np.empty((3, n, count)),
        "rotation": np.empty((4, n, count)),
        "scale": np.empty((3, n, count)),
    }
    have = {path: np.zeros(n, dtype=bool) for path in trs}
    for members, values in evaluate_channels(channels, times):
        path = channels[members[0]].path
        slots = np.array([slot[channels[c].node] for c in members])
        trs[path][:, slots] = np.moveaxis(values, 1, 0)
        have[path][slots] = True
    index = np.array([plan.index[i] for i in nodes])
    for path, values in trs.items():
        missing = np.flatnonzero(~have[path])
        if len(missing):
            values[:, missing] = plan.rest_trs[path][:, index[missing], None]
    unit = np.all(trs["scale"] == 1.0)
    local = compose_components(trs["translation"], trs["rotation"], None if unit else trs["scale"])
    # nodes are sorted by level: each level's animated nodes are one run of them
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    levels = np.array([plan.position[i][0] for i in nodes])
    where = np.array([plan.position[i][1] for i in nodes])
    starts = np.flatnonzero(np.r_[True, levels[1:] != levels[:-1]])
    for a, b in zip(starts, [*starts[1:], n], strict=True):
        out[int(levels[a])] = (where[a:b], local[:, :, a:b])
    return out
