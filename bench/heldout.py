"""A character the size of the held-out one that issue 23 measured: 34,158 vertices, 18 bones, one 34.88 s
clip of 1,309 LINEAR keys (37.5 keys/s) whose times carry the float32 jitter such files have.

Built in code, so benches and tests can bake it without shipping a 2 MB asset:
``python bench/heldout.py OUT.glb`` writes it; :func:`heldout_glb` returns the bytes.

The skeleton is a spine of 6 joints with two arms and two legs of 3 each. Each bone wears a tube of
22-vertex rings (1,551 rings in all) closed by one vertex at either end; ring vertices blend between
their bone and its neighbours near the joints. The motion is a sum of slow sines with per-key noise
(as motion capture has), so the path is piecewise linear with a kink at every key.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from bonevat.io.gltf_builder import GltfBuilder

VERTICES = 34_158
BONES = 18
KEYS = 1_309
DURATION = 34.88
SEGMENTS = 22
RINGS = (VERTICES - 2 * BONES) // SEGMENTS  # 1,551

#: (parent, offset from the parent joint) per bone: spine 0-5, arms 6-11, legs 12-17
_LAYOUT = [(-1, (0, 1.0, 0))] + [(i, (0, 0.12, 0)) for i in range(5)]
for side in (1, -1):
    _LAYOUT += [(4, (side * 0.18, 0.05, 0)), (None, (side * 0.28, 0, 0)), (None, (side * 0.25, 0, 0))]
for side in (1, -1):
    _LAYOUT += [(0, (side * 0.1, -0.05, 0)), (None, (0, -0.42, 0)), (None, (0, -0.4, 0))]
_LAYOUT = [(len(_LAYOUT[:i]) - 1 if p is None else p, o) for i, (p, o) in enumerate(_LAYOUT)]


def _quat(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    return np.concatenate([np.sin(angle / 2)[..., None] * axis, np.cos(angle / 2)[..., None]], -1)


def _rest() -> tuple[np.ndarray, np.ndarray]:
    """(parents, world joint positions) of the rest pose (no rotations at rest)."""
    parents = np.array([p for p, _ in _LAYOUT])
    world = np.zeros((BONES, 3))
    for i, (p, o) in enumerate(_LAYOUT):
        world[i] = (world[p] if p >= 0 else 0) + np.asarray(o, float)
    return parents, world


def _tubes(parents: np.ndarray, world: np.ndarray):
    """Positions, joints, weights and triangles of one tube per bone (from its joint to its child's, or
    along its offset for a leaf)."""
    children = {p: i for i, p in reversed(list(enumerate(parents))) if p >= 0}
    rings = np.full(BONES, RINGS // BONES)
    rings[: RINGS - rings.sum()] += 1
    pos, joints, weights, tris = [], [], [], []
    base = 0
    for b in range(BONES):
        start = world[b]
        end = world[children[b]] if b in children else world[b] + np.asarray(_LAYOUT[b][1], float)
        axis = end - start
        length = np.linalg.norm(axis)
        u = axis / length
        side = np.cross(u, [0, 0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0, 0])
        side /= np.linalg.norm(side)
        up = np.cross(u, side)
        n = rings[b]
        s = (np.arange(n) + 0.5) / n
        a = 2 * np.pi * np.arange(SEGMENTS) / SEGMENTS
        radius = 0.04 + 0.02 * np.sin(np.pi * s)
        ring = (
            start
            + s[:, None, None] * axis
            + radius[:, None, None] * (np.cos(a)[None, :, None] * side + np.sin(a)[None, :, None] * up)
        )
        caps = np.stack([start, end])
        pos += [ring.reshape(-1, 3), caps]
        # near either end a ring shares its weight with the neighbouring bone
        parent = parents[b] if parents[b] >= 0 else b
        child = children.get(b, b)
        w_parent = np.clip(0.5 - s / 0.3, 0, 0.5)
        w_child = np.clip(0.5 - (1 - s) / 0.3, 0, 0.5)
        j = np.zeros((n, 4), int)
        w = np.zeros((n, 4))
        j[:, 0], j[:, 1], j[:, 2] = b, parent, child
        w[:, 0], w[:, 1], w[:, 2] = 1 - w_parent - w_child, w_parent, w_child
        j = np.repeat(j, SEGMENTS, 0)
        w = np.repeat(w, SEGMENTS, 0)
        joints += [j, np.array([[parent, b, 0, 0], [b, child, 0, 0]])]
        weights += [w, np.array([[0.5, 0.5, 0, 0], [0.5, 0.5, 0, 0]])]
        r = np.arange(n - 1)[:, None]
        k = np.arange(SEGMENTS)[None, :]
        a0 = base + r * SEGMENTS + k
        a1 = base + r * SEGMENTS + (k + 1) % SEGMENTS
        quads = np.stack([a0, a0 + SEGMENTS, a1, a1, a0 + SEGMENTS, a1 + SEGMENTS], -1).reshape(-1, 3)
        cap0, cap1 = base + n * SEGMENTS, base + n * SEGMENTS + 1
        fan0 = np.stack([np.full(SEGMENTS, cap0), base + (k[0] + 1) % SEGMENTS, base + k[0]], 1)
        last = base + (n - 1) * SEGMENTS
        fan1 = np.stack([np.full(SEGMENTS, cap1), last + k[0], last + (k[0] + 1) % SEGMENTS], 1)
        tris += [quads, fan0, fan1]
        base += n * SEGMENTS + 2
    return (np.concatenate(pos), np.concatenate(joints), np.concatenate(weights), np.concatenate(tris))


def key_times(seed: int = 0) -> np.ndarray:
    """1,309 key times 1/37.5 s apart with ±25 µs of jitter, stored as float32 (spacing 0.02663 to
    0.02673 s, as the held-out file's)."""
    rng = np.random.default_rng(seed)
    t = np.arange(KEYS) * (DURATION / (KEYS - 1))
    t[1:-1] += rng.uniform(-2.5e-5, 2.5e-5, KEYS - 2)
    return t.astype(np.float32)


def heldout_glb(seed: int = 0) -> bytes:
    parents, world = _rest()
    positions, joints, weights, tris = _tubes(parents, world)
    assert len(positions) == VERTICES
    b = GltfBuilder()
    nodes: list[int] = []
    for i, (p, o) in enumerate(_LAYOUT):
        nodes.append(b.node(f"bone{i:02d}", nodes[p] if p >= 0 else None, translation=o))
    prim = {
        "attributes": {
            "POSITION": b.accessor(positions, bounds=True),
            "JOINTS_0": b.accessor(joints, np.uint16),
            "WEIGHTS_0": b.accessor(weights),
        },
        "indices": b.accessor(tris.reshape(-1), np.uint32),
    }
    mesh = b.mesh("body", [prim])
    b.node("body", mesh=mesh, skin=0)
    binds = np.repeat(np.eye(4)[None], BONES, 0)
    binds[:, :3, 3] = -world
    b.skin(nodes, binds)
    rng = np.random.default_rng(seed + 1)
    t = key_times(seed)
    td = t.astype(float)
    channels = []
    for i, n in enumerate(nodes):
        axis = rng.normal(size=3)
        freq = rng.uniform(0.3, 1.4, 2)
        amp = rng.uniform(0.3, 0.9) if i else 0.2
        angle = amp * (np.sin(2 * np.pi * freq[0] * td) + 0.5 * np.sin(2 * np.pi * freq[1] * td + i))
        angle += rng.normal(0, 0.01, KEYS)  # capture noise: a kink at every key
        channels.append((n, "rotation", "LINEAR", t, _quat(np.broadcast_to(axis, (KEYS, 3)), angle)))
    sway = np.stack([0.05 * np.sin(2 * np.pi * 0.5 * td), 1.0 + 0.02 * np.sin(2 * np.pi * td), 0 * td], 1)
    channels.append((nodes[0], "translation", "LINEAR", t, sway))
    b.animation("take", channels)
    return b.glb()


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "heldout.glb")
    out.write_bytes(heldout_glb())
    print(f"{out}: {VERTICES:,} vertices, {BONES} bones, {KEYS:,} keys over {DURATION} s")
