"""The embedded default: a small skinned creature built in code, so bonevat runs with no files.

A tapered, upright tube on a five-bone spine with a head joint, two eyes rigidly parented to the
head, and three clips that between them use every glTF interpolation: ``sway`` (LINEAR, a closed
loop, eyes blinking with STEP keys of uniform scale), ``strike`` (CUBICSPLINE) and ``nod`` (STEP).
"""

from __future__ import annotations

import numpy as np

from bonevat.encode.skin import quantize_weights
from bonevat.io.gltf_builder import GltfBuilder

SPINE = 5
BONE_LENGTH = 0.4
RING = 16


def _axis_angle(axis, angle) -> np.ndarray:
    """(..., 4) xyzw quaternions about a fixed axis by angles (...,)."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([np.sin(angle / 2) * axis, np.cos(angle / 2)], axis=-1)


def _tube():
    """Positions, normals, tangents, uvs, indices and per-vertex heights of a tapered tube."""
    height = SPINE * BONE_LENGTH
    rings = 4 * SPINE + 1
    h = np.linspace(0.0, height, rings)
    radius = 0.18 * (1.0 - 0.55 * h / height)
    a = np.linspace(0.0, 2 * np.pi, RING, endpoint=False)
    ca, sa = np.cos(a), np.sin(a)
    pos = np.stack([np.outer(radius, ca), np.repeat(h[:, None], RING, 1), np.outer(radius, sa)], -1)
    slope = 0.18 * 0.55 / height
    nrm = np.stack([np.tile(ca, (rings, 1)), np.full((rings, RING), slope), np.tile(sa, (rings, 1))], -1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    tan = np.stack(
        [-np.tile(sa, (rings, 1)), np.zeros((rings, RING)), np.tile(ca, (rings, 1)), np.ones((rings, RING))],
        -1,
    )
    uv = np.stack(np.meshgrid(np.arange(RING) / RING, h / height), -1)
    idx = []
    for r in range(rings - 1):
        for k in range(RING):
            i0, i1 = r * RING + k, r * RING + (k + 1) % RING
            j0, j1 = i0 + RING, i1 + RING
            idx += [i0, j0, i1, i1, j0, j1]
    return (
        pos.reshape(-1, 3),
        nrm.reshape(-1, 3),
        tan.reshape(-1, 4),
        uv.reshape(-1, 2),
        np.array(idx, np.uint32),
        np.repeat(h, RING),
    )


def _sphere(radius: float, n: int = 8):
    lat = np.linspace(0, np.pi, n + 1)
    lon = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
    d = np.stack(
        [
            np.outer(np.sin(lat), np.cos(lon)),
            np.outer(np.cos(lat), np.ones_like(lon)),
            np.outer(np.sin(lat), np.sin(lon)),
        ],
        -1,
    ).reshape(-1, 3)
    idx = []
    m = 2 * n
    for r in range(n):
        for k in range(m):
            i0, i1 = r * m + k, r * m + (k + 1) % m
            idx += [i0, i0 + m, i1, i1, i0 + m, i1 + m]
    return d * radius, d, np.array(idx, np.uint32)


def _weights(heights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smooth three-bone weights by distance along the spine: joints (V, 4), UNORM8 weights (V, 4)."""
    centers = (np.arange(SPINE) + 0.5) * BONE_LENGTH
    d = np.abs(heights[:, None] - centers[None])
    w = np.exp(-0.5 * (d / (0.45 * BONE_LENGTH)) ** 2)
    order = np.argsort(-w, axis=1)[:, :3]
    top = np.take_along_axis(w, order, 1)
    top /= top.sum(1, keepdims=True)
    joints = np.concatenate([order, np.zeros((len(w), 1), int)], 1)
    weights = np.concatenate([top, np.zeros((len(w), 1))], 1)
    stored = quantize_weights(weights)
    return np.where(stored > 0, joints, 0), stored


def creature_glb() -> bytes:
    """The demo creature as GLB bytes."""
    b = GltfBuilder()
    b.doc["materials"] = [
        {
            "name": "skin",
            "pbrMetallicRoughness": {
                "baseColorFactor": [0.35, 0.62, 0.3, 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": 0.7,
            },
        },
        {
            "name": "eye",
            "pbrMetallicRoughness": {
                "baseColorFactor": [0.95, 0.95, 0.9, 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": 0.3,
            },
        },
    ]
    root = b.node("creature")
    bones = []
    parent = root
    for i in range(SPINE):
        parent = b.node(f"spine{i}", parent, translation=[0, 0 if i == 0 else BONE_LENGTH, 0])
        bones.append(parent)
    head = b.node("head", parent, translation=[0, BONE_LENGTH, 0])
    bones.append(head)

    pos, nrm, tan, uv, idx, heights = _tube()
    joints, weights = _weights(heights)
    prim = {
        "attributes": {
            "POSITION": b.accessor(pos, bounds=True, target=34962),
            "NORMAL": b.accessor(nrm, target=34962),
            "TANGENT": b.accessor(tan, target=34962),
            "TEXCOORD_0": b.accessor(uv, target=34962),
            "JOINTS_0": b.accessor(joints, np.uint8, target=34962),
            "WEIGHTS_0": b.accessor(weights, np.uint8, normalized=True, target=34962),
        },
        "indices": b.accessor(idx, np.uint32, target=34963),
        "material": 0,
    }
    b.node("body", mesh=b.mesh("body", [prim]), skin=0)
    bind_world = np.repeat(np.eye(4)[None], len(bones), 0)
    bind_world[:, 1, 3] = np.arange(len(bones)) * BONE_LENGTH
    b.skin(bones, np.linalg.inv(bind_world), name="creature")

    epos, enrm, eidx = _sphere(0.045)
    eye_mesh = b.mesh(
        "eye",
        [
            {
                "attributes": {
                    "POSITION": b.accessor(epos, bounds=True, target=34962),
                    "NORMAL": b.accessor(enrm, target=34962),
                },
                "indices": b.accessor(eidx, np.uint32, target=34963),
                "material": 1,
            }
        ],
    )
    eyes = [
        b.node(f"eye_{side}", head, mesh=eye_mesh, translation=[x, 0.12, 0.08])
        for side, x in (("L", -0.06), ("R", 0.06))
    ]

    # sway: a travelling wave along the spine, closed (the last key repeats the first).
    t = np.linspace(0.0, 2.0, 17)
    sway = []
    for i, node in enumerate(bones[:SPINE]):
        angle = 0.22 * np.sin(2 * np.pi * t / 2.0 - 0.9 * i)
        sway.append((node, "rotation", "LINEAR", t, _axis_angle([0, 0, 1], angle)))
    blink_t = np.array([0.0, 0.9, 1.05, 2.0])
    blink = np.array([[1, 1, 1], [0.3, 0.3, 0.3], [1, 1, 1], [1, 1, 1]], dtype=float)
    for eye in eyes:
        sway.append((eye, "scale", "STEP", blink_t, blink))
    b.animation("sway", sway)

    # strike: rear back, then lunge forward; Hermite keys with finite-difference tangents.
    t = np.array([0.0, 0.4, 0.7, 1.2])
    lean = np.array([0.0, -0.35, 0.5, 0.0])
    strike = []
    for node in bones[1:SPINE]:
        q = _axis_angle([1, 0, 0], lean)
        dq = np.gradient(q, t, axis=0)
        strike.append((node, "rotation", "CUBICSPLINE", t, np.stack([dq, q, dq], 1).reshape(-1, 4)))
    lift = np.array([[0, 0, 0], [0, -0.05, -0.1], [0, 0.05, 0.25], [0, 0, 0]], dtype=float)
    dl = np.gradient(lift, t, axis=0)
    strike.append((bones[0], "translation", "CUBICSPLINE", t, np.stack([dl, lift, dl], 1).reshape(-1, 3)))
    b.animation("strike", strike)

    # nod: the head snaps between poses (STEP).
    t = np.array([0.0, 0.5, 1.0, 1.5])
    b.animation("nod", [(head, "rotation", "STEP", t, _axis_angle([1, 0, 0], [0.0, 0.4, 0.0, 0.4]))])
    return b.glb()
