"""Engine import simulators: a bake as Unreal, Unity or Godot holds it after import, for the parity
tests to run that engine's emitted shader on (tests/test_engines.py).

Each engine module applies, step by step, what that engine's importers do to the EXR and the GLB,
each step citing the engine source or document it follows, and returns an :class:`Imported`. The
engines cannot run here; what is simulated is the data path, what runs is the emitted shader.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bonevat.io.bake_reader import BakeFiles


@dataclass
class Vertices:
    """Every encoded vertex, meshes and primitives in bake order, as a vertex shader reads them.

    position, normal : (V, 3); tangent : (V, 4); color : (V, 4) in 0..1; uv1, uv2 : (V, 2); float32
    """

    position: np.ndarray
    normal: np.ndarray
    tangent: np.ndarray
    color: np.ndarray
    uv1: np.ndarray
    uv2: np.ndarray

    def replace(self, **arrays) -> Vertices:
        return Vertices(**{**self.__dict__, **{k: np.asarray(v, np.float32) for k, v in arrays.items()}})


@dataclass
class Imported:
    """A bake after an engine's import: the texture as the engine's texel rows hold it, the vertices
    in the engine's local space, and the steps that got them there."""

    texture: np.ndarray
    vertices: Vertices
    #: engine local space → glTF space, for comparing with the decoder: p_gltf = to_gltf(p_engine)
    to_gltf: object
    steps: list[str] = field(default_factory=list)
    #: the same for directions (normals), where it differs (a unit scale)
    direction_to_gltf: object = None

    def directions_to_gltf(self, d):
        return (self.direction_to_gltf or self.to_gltf)(d)

    def playback(self, clip: int, start: float, speed: float, loop: bool) -> np.ndarray:
        """The per-instance playback as the engine's shader receives it (float32): by default the
        four values as given (clip, start, speed, loop)."""
        return np.array([clip, start, speed, float(loop)], np.float32)

    def in_source_order(self) -> Vertices:
        """The vertices in the bake's order (an engine that reorders them overrides this)."""
        return self.vertices


def stored_vertices(files: BakeFiles, glb_colors: np.ndarray | None = None) -> tuple[Vertices, np.ndarray]:
    """The GLB's vertices as stored (colours as their integers), and the integer COLOR_0 (V, 4)."""
    cols = {k: [] for k in ("position", "normal", "tangent", "uv1", "uv2")}
    colors = []
    for _, prims in files.meshes:
        for p in prims:
            v = len(p.positions)
            cols["position"].append(p.positions)
            cols["normal"].append(p.normals if p.normals is not None else np.zeros((v, 3), np.float32))
            cols["tangent"].append(p.tangents if p.tangents is not None else np.zeros((v, 4), np.float32))
            cols["uv1"].append(p.uv1)
            cols["uv2"].append(p.uv2 if p.uv2 is not None else np.zeros((v, 2), np.float32))
            colors.append(p.color)
    arrays = {k: np.concatenate(v).astype(np.float32) for k, v in cols.items()}
    color = np.concatenate(colors)
    scale = np.float32(np.iinfo(color.dtype).max)
    return Vertices(color=color.astype(np.float32) / scale, **arrays), color


def texture_as_stored(files: BakeFiles) -> np.ndarray:
    """The EXR's texels in the channel type the bake wrote (RGBA16F or RGBA32F)."""
    dtype = np.float16 if files.meta["precision"] == "half" else np.float32
    return np.ascontiguousarray(files.texture.image.astype(dtype))


def linear_to_srgb(c):
    """The sRGB transfer function (IEC 61966-2-1), float64."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(np.maximum(c, 0.0), 1 / 2.4) - 0.055)


def srgb_to_linear(c):
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, np.power((c + 0.055) / 1.055, 2.4))
