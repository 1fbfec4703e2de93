"""A synthetic character for frame rates: a whip of 6 joints keyed at NTSC 30000/1001 keys/s whose
tip cracks, turning up to 0.3 rad per key for a few keys in a 4 s clip, with float32 key times
(and ±20 µs of jitter, as captured or resampled motion has). Fast rotations per key, in bursts:
what even frames pay for over the whole clip.

``python bench/whip.py OUT.glb`` writes it; :func:`whip_glb` returns the bytes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from bonevat.io.gltf_builder import GltfBuilder

JOINTS = 6
LENGTH = 0.3
RATE = 30000 / 1001
SECONDS = 4.0
SEGMENTS = 12
RINGS = 8


def _quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([np.sin(angle / 2)[:, None] * axis, np.cos(angle / 2)[:, None]], 1)


def whip_glb(seed: int = 0) -> bytes:
    rng = np.random.default_rng(seed)
    b = GltfBuilder()
    nodes = []
    for i in range(JOINTS):
        nodes.append(b.node(f"j{i}", nodes[-1] if nodes else None, translation=[0, LENGTH if i else 0, 0]))
    pos, joints, weights, tris = [], [], [], []
    for j in range(JOINTS):
        s = (np.arange(RINGS) + 0.5) / RINGS
        a = 2 * np.pi * np.arange(SEGMENTS) / SEGMENTS
        r = 0.05 * (1 - 0.12 * j)
        y = (j + s) * LENGTH
        ring = np.stack(np.broadcast_arrays(r * np.cos(a)[None], y[:, None], r * np.sin(a)[None]), -1)
        base = len(pos) and sum(len(p) for p in pos)
        pos.append(ring.reshape(-1, 3))
        nxt = min(j + 1, JOINTS - 1)
        w_next = np.clip((s - 0.7) / 0.6, 0, 0.5)
        jj = np.zeros((RINGS, 4), int)
        ww = np.zeros((RINGS, 4))
        jj[:, 0], jj[:, 1] = j, nxt
        ww[:, 0], ww[:, 1] = 1 - w_next, w_next
        joints.append(np.repeat(jj, SEGMENTS, 0))
        weights.append(np.repeat(ww, SEGMENTS, 0))
        rr = np.arange(RINGS - 1)[:, None]
        k = np.arange(SEGMENTS)[None]
        a0 = base + rr * SEGMENTS + k
        a1 = base + rr * SEGMENTS + (k + 1) % SEGMENTS
        tris.append(np.stack([a0, a0 + SEGMENTS, a1, a1, a0 + SEGMENTS, a1 + SEGMENTS], -1).reshape(-1, 3))
    positions = np.concatenate(pos)
    prim = {
        "attributes": {
            "POSITION": b.accessor(positions, bounds=True),
            "JOINTS_0": b.accessor(np.concatenate(joints), np.uint16),
            "WEIGHTS_0": b.accessor(np.concatenate(weights)),
        },
        "indices": b.accessor(np.concatenate(tris).reshape(-1), np.uint32),
    }
    mesh = b.mesh("whip", [prim])
    b.node("whip", mesh=mesh, skin=0)
    binds = np.repeat(np.eye(4)[None], JOINTS, 0)
    binds[:, 1, 3] = -LENGTH * np.arange(JOINTS)
    b.skin(nodes, binds)
    keys = round(SECONDS * RATE) + 1
    t = np.arange(keys) / RATE
    t[1:-1] += rng.uniform(-2e-5, 2e-5, keys - 2)
    t = t.astype(np.float32)
    td = t.astype(float)
    channels = []
    for i, n in enumerate(nodes):
        swing = 0.25 * np.sin(2 * np.pi * 0.5 * td + 0.6 * i)
        # the crack: a burst of rotation near 1.5 s and 3 s, fastest at the tip
        burst = sum(np.exp(-(((td - c) / 0.08) ** 2)) for c in (1.5, 3.0))
        angle = swing + (0.04 + 0.06 * i) * burst * np.sin(2 * np.pi * 6 * td)
        channels.append((n, "rotation", "LINEAR", t, _quat([0, 0, 1], angle)))
    b.animation("crack", channels)
    return b.glb()


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "whip.glb")
    out.write_bytes(whip_glb())
    print(f"{out}: {JOINTS} joints, keys at 30000/1001 per second over {SECONDS} s")
