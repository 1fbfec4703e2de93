"""three.js, Babylon.js and WebGPU / wgpu: the shared ``shaders/`` files are their profile as they are.

bonevat-three compiles ``bonevat.glsl`` with the row origin at the bottom (three.js's EXRLoader writes
scanline y to row H − 1 − y); WebGPU uploads the EXR top-down, so ``bonevat.wgsl`` keeps its default.
"""

from __future__ import annotations

from bonevat.engines import Engine

FLOAT_TEXTURE = {"half": "HalfFloatType (RGBA16F)", "float": "FloatType (RGBA32F)"}

THREE = Engine(
    name="three",
    title="three.js",
    row_origin="bottom",
    uv_v="kept",
    color_bits=16,
    uv_storage="32-bit float (GLTFLoader)",
    second_index_set="uv2",
    texture_format=FLOAT_TEXTURE,
    import_rules=(),
    files=lambda meta: {},
    shared=("bonevat.glsl", "bonevat_three.js", "bonevat-sockets.js", "bonevat-lod.js"),
)

#: bonevat-babylon splices ``bonevat.glsl`` (on Babylon's WebGPUEngine, ``bonevat.wgsl``) into
#: Babylon's materials with the row origin at the bottom (Babylon's EXR loader, like three.js's,
#: writes scanline y to row H − 1 − y) and ships fflate for the EXR's ZIP decompression
#: (docs/engines/babylon.md).
BABYLON = Engine(
    name="babylon",
    title="Babylon.js",
    row_origin="bottom",
    uv_v="kept",
    color_bits=16,
    uv_storage="32-bit float (Babylon's glTF loader keeps the float accessor)",
    second_index_set="uv3",
    texture_format={
        "half": "HALF_FLOAT (RGBA16F, EXROutputType.HalfFloat)",
        "float": "FLOAT (RGBA32F, EXROutputType.Float)",
    },
    import_rules=(),
    files=lambda meta: {},
    shared=("bonevat.glsl", "bonevat.wgsl", "bonevat_babylon.js", "fflate.js"),
)

WGPU = Engine(
    name="wgpu",
    title="WebGPU",
    row_origin="top",
    uv_v="kept",
    color_bits=16,
    uv_storage="as uploaded (float32x2)",
    second_index_set="TEXCOORD_2",
    texture_format={"half": "rgba16float", "float": "rgba32float"},
    import_rules=(),
    files=lambda meta: {},
    shared=("bonevat.wgsl",),
)
