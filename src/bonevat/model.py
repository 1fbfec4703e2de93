"""The character as plain data: dataclasses of numpy arrays, no I/O, nothing heavy imported.

Conventions: column vectors, ``world = parent_world @ local``; quaternions are (x, y, z, w) as in
glTF; positions in the source's scene units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

TRS_PATHS = ("translation", "rotation", "scale")


@dataclass
class Node:
    """A node of the scene graph in its rest (default) pose.

    matrix : (4, 4) float64, the rest local transform
    translation, rotation, scale : (3,), (4,) xyzw, (3,) float64; what animation channels replace
    """

    name: str
    parent: int
    matrix: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    mesh: int | None = None
    skin: int | None = None
    children: list[int] = field(default_factory=list)


@dataclass
class Channel:
    """One animated property of one node.

    times : (K,) float64, strictly increasing keyframe times in seconds
    values : (K, C) float64, or (K, 3, C) for CUBICSPLINE as (in-tangent, value, out-tangent)
    """

    node: int
    path: str
    interpolation: str
    times: np.ndarray
    values: np.ndarray


@dataclass
class Clip:
    """A named animation: every channel plays from ``start`` to ``end`` (seconds)."""

    name: str
    channels: list[Channel]
    start: float
    end: float
    #: the file the clip was read from (named by errors about it)
    source: str = ""

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass
class Skin:
    """joints : (J,) int node indices; inverse_binds : (J, 4, 4) float64."""

    name: str
    joints: np.ndarray
    inverse_binds: np.ndarray


@dataclass
class Primitive:
    """One draw of a mesh, vertex arrays as read from the source.

    positions : (V, 3) float64
    normals : (V, 3) float64 or None
    tangents : (V, 4) float64 or None (xyz, handedness w)
    uv0 : (V, 2) float64 or None
    joints : (V, N) int64 or None, indices into the skin's joint list
    weights : (V, N) float64 or None
    indices : (I,) uint32 or None
    """

    positions: np.ndarray
    normals: np.ndarray | None = None
    tangents: np.ndarray | None = None
    uv0: np.ndarray | None = None
    joints: np.ndarray | None = None
    weights: np.ndarray | None = None
    indices: np.ndarray | None = None
    mode: int = 4
    material: int | None = None
    morph_targets: int = 0
    dropped_attributes: list[str] = field(default_factory=list)

    @property
    def vertex_count(self) -> int:
        return len(self.positions)


@dataclass
class Mesh:
    name: str
    primitives: list[Primitive]


@dataclass
class Scene:
    """Everything read from one source file that matters for skinning.

    roots : node indices of the scene that is baked (the default scene)
    materials : opaque material data that writers carry through unchanged
    notes : things the reader ignored, for the warnings of the bake
    source_info : what the reader records about a non-glTF source's conventions (format, units,
        up axis, time codes), written into bonevat.json's source record
    lod_nodes : glTF ``MSFT_lod``: node index → the node indices of its lower LODs, LOD 1 first
    """

    path: str
    sha256: str
    nodes: list[Node]
    meshes: list[Mesh]
    skins: list[Skin]
    clips: list[Clip]
    roots: list[int]
    materials: Any = None
    notes: list[str] = field(default_factory=list)
    source_info: dict[str, Any] = field(default_factory=dict)
    lod_nodes: dict[int, list[int]] = field(default_factory=dict)
