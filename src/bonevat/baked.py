"""What a bake produces, as plain data: the options it ran with, the encoded meshes, the clips in
the texture and the result :func:`bonevat.bake.bake` returns (in memory; :mod:`bonevat.output`
writes it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bonevat.encode.layout import InfluenceLayout
from bonevat.encode.skin import InfluenceStats
from bonevat.encode.texture import TextureLayout
from bonevat.errors import BakeWarning
from bonevat.rig import Character
from bonevat.tolerances import DEFAULT, Tolerances

PRECISIONS = ("half", "float", "auto")
HALF_MAX = float(np.finfo(np.float16).max)


@dataclass(frozen=True)
class BakeOptions:
    """What to bake and how. Defaults are what ``bonevat bake`` uses."""

    mode: str = "lbs"
    #: frames per second of every clip, or None: each clip's own, chosen by measurement
    #: (:mod:`bonevat.stages.grids`)
    fps: float | None = None
    clips: tuple[str, ...] | None = None
    precision: str = "auto"
    max_size: int = 8192
    name: str | None = None
    rebind: bool = False
    weight_bits: int = 8
    #: engine profiles to write (``bonevat.engines``): None = every engine that can hold the bake;
    #: a tuple = these (``name`` or ``name:version``, e.g. ``unreal:5.4``), each of which must hold it
    engines: tuple[str, ...] | None = None
    #: auto | keep | extract (``bonevat.rootmotion``): auto extracts when some clip travels
    root_motion: str = "auto"
    progress: bool = False
    tolerances: Tolerances = DEFAULT
    #: generated mesh LODs (:mod:`bonevat.lod`): triangle fractions of LOD 0, strictly decreasing,
    #: each in (0, 1); () = none
    lods: tuple[float, ...] = ()
    #: which vertices the LOD simplifier keeps in place: all | bones | seams | none
    lod_lock: str = "soft"


@dataclass
class EncodedPrimitive:
    """A static primitive ready to write: arrays in output dtypes.

    positions, normals : (V, 3) float32; tangents : (V, 4) float32; uv0 : (V, 2) float32
    attributes : packed skin, {"COLOR_0": (V, 4) uint8, "TEXCOORD_1": (V, 2) float32, ...}
    """

    positions: np.ndarray
    normals: np.ndarray | None
    tangents: np.ndarray | None
    uv0: np.ndarray | None
    attributes: dict[str, np.ndarray]
    indices: np.ndarray | None
    material: int | None
    mode: int


@dataclass
class EncodedMesh:
    name: str
    rigid: bool
    primitives: list[EncodedPrimitive]

    @property
    def vertex_count(self) -> int:
        return sum(len(p.positions) for p in self.primitives)


@dataclass
class BakedClip:
    """A clip in the texture. first_row : texture row of frame 0; start : source time of frame 0.

    closed : the last pose repeats the first, so a loop period is the duration; an open clip loops
    with one more frame interval that blends its last pose into its first.
    """

    name: str
    first_row: int
    frames: int
    rate: float
    duration: float
    start: float
    closed: bool
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    mesh_bounds: list[tuple[np.ndarray, np.ndarray]]
    #: (x, z, yaw) over one loop when the bake extracts root motion, else None
    root_displacement: np.ndarray | None = None
    #: how the clip's rate was chosen (:class:`bonevat.stages.grids.ClipGrid`)
    grid: object | None = None

    @property
    def period(self) -> float:
        """Seconds of one loop (see :class:`bonevat.decode.ClipRows`)."""
        if self.frames < 2:
            return 0.0
        return self.duration if self.closed else self.duration + 1.0 / self.rate


@dataclass
class BakeResult:
    name: str
    options: BakeOptions
    character: Character
    layout: TextureLayout
    image: np.ndarray
    precision: str
    influences: InfluenceLayout
    clips: list[BakedClip]
    meshes: list[EncodedMesh]
    diagonals: np.ndarray
    scene_diagonal: float
    influence_stats: InfluenceStats
    texture_drift: float
    fit_error: float
    warnings: list[BakeWarning] = field(default_factory=list)
    #: index of the root-motion bone when the bake extracts root motion (its curve is the slot
    #: after the last bone), else None
    root_bone: int | None = None
    #: per mesh, the influence LODs' errors (:func:`bonevat.accuracy.lod_errors`)
    lod_error: list[dict] = field(default_factory=list)
    #: mesh LOD levels 1, 2, ... (:class:`bonevat.lod.levels.LodLevel`); empty without LODs
    mesh_lods: list = field(default_factory=list)
    #: per mesh, the mesh LODs' table (:func:`bonevat.lod.switch.measure`) and ``mesh_lods.switch``
    #: (:func:`bonevat.lod.switch.switch_rows`); empty / None without LODs
    mesh_lod_error: list = field(default_factory=list)
    mesh_lod_switch: dict | None = None

    @property
    def texture_bytes(self) -> int:
        return int(self.image.nbytes)

    def clip_bytes(self, clip: BakedClip) -> int:
        """Bytes of the texels holding ``clip``'s frames (every slot, every texel; the texture's
        padding aside)."""
        texel = 4 * self.image.dtype.itemsize
        return clip.frames * self.layout.bones * self.layout.texels_per_bone * texel

    @property
    def vertex_vat_bytes(self) -> int:
        """What classic vertex VAT needs for the same meshes and frames (see :func:`vertex_vat_bytes`)."""
        return vertex_vat_bytes(sum(m.vertex_count for m in self.meshes), sum(c.frames for c in self.clips))

    @property
    def vertex_attribute_bytes(self) -> int:
        return int(sum(a.nbytes for m in self.meshes for p in m.primitives for a in p.attributes.values()))


#: Classic vertex VAT (the SideFX soft-body layout): per vertex per frame, an RGBA16F position
#: texel and an RGBA16F normal texel.
VERTEX_VAT_BYTES_PER_VERTEX_FRAME = 2 * 4 * 2


def vertex_vat_bytes(vertices: int, frames: int) -> int:
    """Bytes of vertex-VAT textures for ``vertices`` over ``frames``: V × F × (8 + 8)."""
    return vertices * frames * VERTEX_VAT_BYTES_PER_VERTEX_FRAME
