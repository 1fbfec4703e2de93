"""Synthetic rigs built in code for the tests (glTF documents through GltfBuilder)."""

from __future__ import annotations

import numpy as np

from bonevat.io.gltf_builder import GltfBuilder


def axis_angle(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    angle = np.asarray(angle, float)[..., None]
    return np.concatenate([np.sin(angle / 2) * axis, np.cos(angle / 2)], -1)


def strip_mesh(builder: GltfBuilder, joints, weights, positions=None, extra: dict | None = None) -> dict:
    """A primitive of len(joints) vertices along +y with the given JOINTS/WEIGHTS (N per vertex).

    joints, weights : (V, N) with N a multiple of 4 → JOINTS_0.., WEIGHTS_0..
    """
    joints = np.asarray(joints)
    weights = np.asarray(weights, float)
    v = len(joints)
    if positions is None:
        positions = np.stack([np.zeros(v), np.linspace(0.0, 1.0, v), np.zeros(v)], 1)
    attrs = {"POSITION": builder.accessor(positions, bounds=True)}
    for n in range(joints.shape[1] // 4):
        attrs[f"JOINTS_{n}"] = builder.accessor(joints[:, 4 * n : 4 * n + 4], np.uint16)
        attrs[f"WEIGHTS_{n}"] = builder.accessor(weights[:, 4 * n : 4 * n + 4])
    attrs.update(extra or {})
    return {"attributes": attrs}


def chain_rig(bones: int = 3, length: float = 1.0, clip: bool = True, ibm: bool = True):
    """A chain of ``bones`` joints along +y, one vertex per joint bound fully to it.

    Returns (builder, joint node indices). The clip 'bend' rotates every joint about z by 0.5·t
    (LINEAR, t = 0..1).
    """
    b = GltfBuilder()
    nodes, parent = [], None
    for i in range(bones):
        parent = b.node(f"j{i}", parent, translation=[0, 0 if i == 0 else length, 0])
        nodes.append(parent)
    v = np.arange(bones)
    joints = np.zeros((bones, 4), int)
    joints[:, 0] = v
    weights = np.zeros((bones, 4))
    weights[:, 0] = 1.0
    pos = np.stack([np.full(bones, 0.1), v * length, np.zeros(bones)], 1)
    mesh = b.mesh("strip", [strip_mesh(b, joints, weights, pos)])
    b.node("strip", mesh=mesh, skin=0)
    bind = np.repeat(np.eye(4)[None], bones, 0)
    bind[:, 1, 3] = v * length
    b.skin(nodes, np.linalg.inv(bind) if ibm else None)
    if clip:
        t = np.array([0.0, 1.0])
        b.animation("bend", [(n, "rotation", "LINEAR", t, axis_angle([0, 0, 1], [0.0, 0.5])) for n in nodes])
    return b, nodes


def turning_rig_glb(clips: dict, length: float = 2.0, interpolation: str = "LINEAR") -> bytes:
    """Joint j0 at the origin turning about z, its child j1 a ``length`` up holding one vertex at its
    origin (a second vertex at j0's never moves, so the mesh's diagonal is ``length``); one clip
    per entry of ``clips``: name → (key times, angles in radians)."""
    b = GltfBuilder()
    j0 = b.node("j0", None)
    j1 = b.node("j1", j0, translation=[0, length, 0])
    pos = np.array([[0.0, 0.0, 0.0], [0.0, length, 0.0]])
    mesh = b.mesh("strip", [strip_mesh(b, [[0, 0, 0, 0], [1, 0, 0, 0]], [[1.0, 0, 0, 0]] * 2, pos)])
    b.node("strip", mesh=mesh, skin=0)
    bind = np.repeat(np.eye(4)[None], 2, 0)
    bind[1, 1, 3] = length
    b.skin([j0, j1], np.linalg.inv(bind))
    for name, (t, angle) in clips.items():
        b.animation(name, [(j0, "rotation", interpolation, np.asarray(t), axis_angle([0, 0, 1], angle))])
    return b.glb()
