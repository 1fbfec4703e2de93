"""The two tables that define every bit bonevat writes: texel layouts and vertex attributes.

The encoder, the decoder, the metadata and the shader generator all read these tables; nothing
else spells out a channel or a bit position.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TexelLayout:
    """How one bone's transform at one frame occupies consecutive texels of a row.

    texels : what each RGBA texel holds, in order
    pivot : the transform is stored about the bone's bind-pose origin p (a constant pivot row
        holds p), so the shader computes D(v) = A (v - p) + p + (D(p) - p); rounding of the
        rotation then moves a vertex in proportion to its distance from its bone, not from the
        mesh origin, and the stored motion D(p) - p is small for in-place clips
    interpolation : how the shader blends the current and the next frame
    """

    mode: str
    texels: tuple[str, ...]
    pivot: bool
    interpolation: str
    holds: str
    holds_name: str

    @property
    def texels_per_bone(self) -> int:
        return len(self.texels)


TEXEL_LAYOUTS: dict[str, TexelLayout] = {
    "lbs": TexelLayout(
        mode="lbs",
        texels=("pivot motion D(p) - p (x, y, z), uniform scale s", "rotation quaternion x, y, z, w"),
        pivot=True,
        interpolation="lerp translation and scale; nlerp quaternion (signs continuous per bone)",
        holds="rotation, translation, uniform scale",
        holds_name="translation + quaternion",
    ),
    "matrix": TexelLayout(
        mode="matrix",
        texels=("row 0 of [A | D(p) - p]", "row 1 of [A | D(p) - p]", "row 2 of [A | D(p) - p]"),
        pivot=True,
        interpolation="lerp rows",
        holds="any affine transform",
        holds_name="a 3×4 matrix",
    ),
    "dqs": TexelLayout(
        mode="dqs",
        texels=("real quaternion x, y, z, w", "dual quaternion x, y, z, w"),
        pivot=False,
        interpolation="lerp both parts (signs continuous per bone), normalise by the real norm",
        holds="rotation, translation",
        holds_name="a dual quaternion",
    ),
    # The classic vertex VAT baseline: one slot per vertex instead of per bone.
    "vertex": TexelLayout(
        mode="vertex",
        texels=("vertex position x, y, z, 1", "vertex normal x, y, z, 0"),
        pivot=False,
        interpolation="lerp positions and normals (normals renormalised)",
        holds="any deformation, per vertex",
        holds_name="per-vertex positions",
    ),
}

#: Modes the baker writes; ``vertex`` is the classic vertex-VAT baseline (bones are vertices).
IMPLEMENTED_MODES = ("lbs", "matrix", "dqs", "vertex")
BONE_MODES = ("lbs", "matrix", "dqs")

#: The pivot row: texel 0 of each bone's slot holds (p.xyz, 1); the others are zero.
PIVOT_ROW = 0
FIRST_FRAME_ROW = 1


@dataclass(frozen=True)
class AttributeChannel:
    """One value stored in a vertex attribute channel.

    attribute : glTF attribute name; channel : component index
    storage : "unorm8" (byte / 255, as the GPU reads a normalized UNSIGNED_BYTE) or "float"
    formula : what the channel holds, in terms of weights w0..w3 and indices i0..i3
    """

    attribute: str
    channel: int
    storage: str
    formula: str


@dataclass(frozen=True)
class InfluenceLayout:
    """How 4 bone indices and weights are packed into vertex attributes."""

    name: str
    max_bones: int
    channels: tuple[AttributeChannel, ...]
    decode: tuple[str, ...]


INFLUENCE_LAYOUTS: dict[str, InfluenceLayout] = {
    "compact7": InfluenceLayout(
        name="compact7",
        max_bones=128,
        channels=(
            AttributeChannel("COLOR_0", 0, "unorm8", "w0"),
            AttributeChannel("COLOR_0", 1, "unorm8", "w1"),
            AttributeChannel("COLOR_0", 2, "unorm8", "w2"),
            AttributeChannel("COLOR_0", 3, "unorm8", "i0"),
            AttributeChannel("TEXCOORD_1", 0, "float", "i1 + 128 * (i3 >> 4)"),
            AttributeChannel("TEXCOORD_1", 1, "float", "i2 + 128 * (i3 & 15)"),
        ),
        decode=(
            "i0 = round(COLOR_0.a * 255)",
            "i1 = TEXCOORD_1.x mod 128",
            "i2 = TEXCOORD_1.y mod 128",
            "i3 = 16 * floor(TEXCOORD_1.x / 128) + floor(TEXCOORD_1.y / 128)",
            "w0, w1, w2 = COLOR_0.rgb (UNORM8); w3 = 1 - (w0 + w1 + w2)",
        ),
    ),
    "wide11": InfluenceLayout(
        name="wide11",
        max_bones=2048,
        channels=(
            AttributeChannel("COLOR_0", 0, "unorm8", "w0"),
            AttributeChannel("COLOR_0", 1, "unorm8", "w1"),
            AttributeChannel("COLOR_0", 2, "unorm8", "w2"),
            AttributeChannel("COLOR_0", 3, "unorm8", "1 (unused)"),
            AttributeChannel("TEXCOORD_1", 0, "float", "i0"),
            AttributeChannel("TEXCOORD_1", 1, "float", "i1"),
            AttributeChannel("TEXCOORD_2", 0, "float", "i2"),
            AttributeChannel("TEXCOORD_2", 1, "float", "i3"),
        ),
        decode=(
            "i0, i1 = TEXCOORD_1.xy; i2, i3 = TEXCOORD_2.xy (integers ≤ 2047, exact in float16)",
            "w0, w1, w2 = COLOR_0.rgb (UNORM8); w3 = 1 - (w0 + w1 + w2)",
        ),
    ),
}


def influence_layout_for(bone_count: int) -> InfluenceLayout:
    """The most compact layout that holds ``bone_count`` bones, or ValueError past the widest."""
    for layout in INFLUENCE_LAYOUTS.values():
        if bone_count <= layout.max_bones:
            return layout
    raise ValueError(f"{bone_count} bones exceed the widest index layout (2048)")
