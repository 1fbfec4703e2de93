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
    """How 4 bone indices and weights are packed into vertex attributes.

    w0_low_bits : bits of w0 stored below COLOR_0.r's eight, in channels the indices leave unused:
        they move e / (255 · 2**w0_low_bits) from w1 to w0, so w0 (and w1) lie on that finer grid
        while w0 + w1, w2 and w3 keep the 8-bit one (8-bit weights only; 16-bit bakes write them
        zero, and zero bits decode exactly as a layout without them)
    """

    name: str
    max_bones: int
    channels: tuple[AttributeChannel, ...]
    decode: tuple[str, ...]
    w0_low_bits: int = 0

    @property
    def w0_steps(self) -> int:
        """Steps of w0's grid per 8-bit step (1 when w0 has no low bits)."""
        return 2**self.w0_low_bits


INFLUENCE_LAYOUTS: dict[str, InfluenceLayout] = {
    "compact7": InfluenceLayout(
        name="compact7",
        max_bones=128,
        channels=(
            AttributeChannel("COLOR_0", 0, "unorm8", "w0 - e / 1020 (w0's high 8 bits)"),
            AttributeChannel("COLOR_0", 1, "unorm8", "w1 + e / 1020"),
            AttributeChannel("COLOR_0", 2, "unorm8", "w2"),
            AttributeChannel("COLOR_0", 3, "unorm8", "i0 + 128 * (e & 1), e = (1020 * w0) mod 4"),
            AttributeChannel("TEXCOORD_1", 0, "float", "i1 + 128 * (i3 >> 4) + 1024 * (e >> 1)"),
            AttributeChannel("TEXCOORD_1", 1, "float", "i2 + 128 * (i3 & 15)"),
        ),
        decode=(
            "a = round(COLOR_0.a * 255); x = TEXCOORD_1.x; y = TEXCOORD_1.y",
            "i0 = a mod 128",
            "i1 = x mod 128",
            "i2 = y mod 128",
            "i3 = 16 * (floor(x / 128) mod 8) + floor(y / 128)",
            "e = floor(a / 128) + 2 * floor(x / 1024) (w0's low 2 bits; 0 in 16-bit bakes and older bakes)",
            "w0 = COLOR_0.r + e / 1020; w1 = COLOR_0.g - e / 1020; w2 = COLOR_0.b (UNORM8)",
            "w3 = 1 - (COLOR_0.r + COLOR_0.g + COLOR_0.b) = 1 - (w0 + w1 + w2)",
        ),
        w0_low_bits=2,
    ),
    "wide11": InfluenceLayout(
        name="wide11",
        max_bones=2048,
        channels=(
            AttributeChannel("COLOR_0", 0, "unorm8", "w0"),
            AttributeChannel("COLOR_0", 1, "unorm8", "w1"),
            AttributeChannel("COLOR_0", 2, "unorm8", "w2"),
            AttributeChannel("COLOR_0", 3, "unorm8", "255 − k: k-th TEXCOORD_2 at one position (unread)"),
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
