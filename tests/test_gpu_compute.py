"""The GPU harness: one shader's logic in WGSL, GLSL and HLSL, executed through wgpu (lavapipe on CI).

Each version loads texels with integer coordinates from an rgba32float and an rgba16float texture,
reads a storage buffer and a uniform, and writes two outputs; the values are small multiples of 1/4,
so every operation is exact and the results must equal numpy's bit for bit.
"""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import need_tool

from bonevat.gpu.compute import GpuError, binding_numbers, gpu_available, run_compute
from bonevat.gpu.spirv import (
    ShaderCompileError,
    compile_glsl,
    compile_hlsl,
    glslang_available,
    optimize_spirv,
    spirv_instruction_count,
)

HEIGHT, WIDTH = 3, 5

WGSL = """
struct Params { scale: f32, offset: u32, width: u32, pad: u32 }
@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var tex: texture_2d<f32>;
@group(0) @binding(2) var<storage, read> coords: array<vec2<u32>>;
@group(0) @binding(3) var<storage, read_write> texels: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> ids: array<u32>;

@compute @workgroup_size(4)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= arrayLength(&coords)) { return; }
    let c = coords[i];
    texels[i] = textureLoad(tex, vec2<i32>(c), 0) * params.scale + f32(params.offset + i);
    ids[i] = c.y * params.width + c.x;
}
"""

GLSL = """#version 450
#extension GL_EXT_samplerless_texture_functions : require
layout(local_size_x = 4) in;
layout(set = 0, binding = 0, std140) uniform Params {
    float scale; uint offset; uint width; uint pad;
} params;
layout(set = 0, binding = 1) uniform texture2D tex;
layout(set = 0, binding = 2, std430) readonly buffer Coords { uvec2 coords[]; };
layout(set = 0, binding = 3, std430) buffer Texels { vec4 texels[]; };
layout(set = 0, binding = 4, std430) buffer Ids { uint ids[]; };

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= uint(coords.length())) { return; }
    uvec2 c = coords[i];
    texels[i] = texelFetch(tex, ivec2(c), 0) * params.scale + float(params.offset + i);
    ids[i] = c.y * params.width + c.x;
}
"""

HLSL = """
cbuffer Params : register(b0) { float scale; uint offset; uint width; uint pad; };
Texture2D<float4> tex : register(t1);
StructuredBuffer<uint2> coords : register(t2);
RWStructuredBuffer<float4> texels : register(u3);
RWStructuredBuffer<uint> ids : register(u4);

[numthreads(4, 1, 1)]
void CSMain(uint3 gid : SV_DispatchThreadID) {
    uint i = gid.x;
    uint n, stride;
    coords.GetDimensions(n, stride);
    if (i >= n) { return; }
    uint2 c = coords[i];
    texels[i] = tex.Load(int3(c, 0)) * scale + float(offset + i);
    ids[i] = c.y * width + c.x;
}
"""

# storage only, no uniform or texture: inputs still start at binding 2, outputs follow them
WGSL_STORAGE_ONLY = """
@group(0) @binding(2) var<storage, read> a: array<u32>;
@group(0) @binding(3) var<storage, read> b: array<f32>;
@group(0) @binding(4) var<storage, read_write> sums: array<f32>;
@group(0) @binding(5) var<storage, read_write> count: array<atomic<u32>>;

@compute @workgroup_size(8)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= arrayLength(&b)) { return; }
    sums[i] = f32(a[i]) * 0.5 + b[i];
    atomicAdd(&count[0], 1u);
}
"""


def _need_gpu() -> None:
    ok, why = gpu_available()
    need_tool(
        ok, f"a WebGPU adapter for compute shaders (lavapipe: apt-get install mesa-vulkan-drivers; {why})"
    )


def _need_glslang() -> None:
    ok, why = glslang_available()
    need_tool(ok, f"glslangValidator (apt-get install glslang-tools; {why})")


def _need_spirv_tools() -> None:
    need_tool(shutil.which("spirv-opt") is not None, "spirv-opt (apt-get install spirv-tools)")


def _shader(language: str) -> tuple[str | bytes, str]:
    """(code, entry point) for one language; GLSL/HLSL compiled with glslang, '-O' through spirv-opt."""
    base = language.removesuffix("-O")
    if base == "wgsl":
        return WGSL, "main"
    _need_glslang()
    code, entry = (compile_glsl(GLSL), "main") if base == "glsl" else (compile_hlsl(HLSL, "CSMain"), "CSMain")
    if language.endswith("-O"):
        _need_spirv_tools()
        code = optimize_spirv(code)
    return code, entry


def _inputs(dtype):
    rng = np.random.default_rng(7)
    texture = (rng.integers(-100, 100, (HEIGHT, WIDTH, 4)) / 4).astype(dtype)
    coords = np.array([[x, y] for y in range(HEIGHT) for x in range(WIDTH)], np.uint32)[::-1].copy()
    coords = np.concatenate([coords, coords[:2]])  # 17 invocations: the last workgroup is partly idle
    scale, offset = 2.0, 7
    uniform = struct_bytes(scale, offset, WIDTH)
    return texture, coords, uniform, scale, offset


def struct_bytes(scale: float, offset: int, width: int) -> bytes:
    """std140 / WGSL-uniform / HLSL-cbuffer bytes of Params {float scale; uint offset, width, pad}."""
    return np.array([scale], np.float32).tobytes() + np.array([offset, width, 0], np.uint32).tobytes()


def test_gpu_available_describes_the_adapter():
    _need_gpu()
    ok, description = gpu_available()
    assert ok and description.strip()


def test_importing_the_harness_does_not_import_wgpu():
    code = "import sys, bonevat, bonevat.gpu.compute, bonevat.gpu.spirv; print('wgpu' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_binding_numbers():
    assert binding_numbers(0, 1) == ([], [2])
    assert binding_numbers(3, 2) == ([2, 3, 4], [5, 6])


@pytest.mark.parametrize("dtype", [np.float32, np.float16], ids=["rgba32float", "rgba16float"])
@pytest.mark.parametrize("language", ["wgsl", "glsl", "glsl-O", "hlsl", "hlsl-O"])
def test_texture_and_storage_reads_match_numpy(language, dtype):
    _need_gpu()
    code, entry = _shader(language)
    texture, coords, uniform, scale, offset = _inputs(dtype)
    n = len(coords)
    texels, ids = run_compute(
        code,
        entry,
        storage_in=[coords],
        storage_out=[((n, 4), np.float32), (n, np.uint32)],
        uniform=uniform,
        texture=texture,
        workgroups=-(-n // 4),
    )
    expected = texture.astype(np.float32)[coords[:, 1], coords[:, 0]] * np.float32(scale)
    expected += (offset + np.arange(n, dtype=np.float32))[:, None]
    assert texels.dtype == np.float32 and texels.shape == (n, 4)
    np.testing.assert_array_equal(texels, expected)
    np.testing.assert_array_equal(ids, coords[:, 1] * WIDTH + coords[:, 0])


def test_bindings_keep_their_numbers_without_uniform_and_texture():
    _need_gpu()
    a = np.arange(10, dtype=np.uint32) * 3
    b = np.linspace(-2, 2, 10, dtype=np.float32)
    sums, count = run_compute(
        WGSL_STORAGE_ONLY,
        "main",
        storage_in=[a, b],
        storage_out=[(10, np.float32), (1, np.uint32)],
        workgroups=(2, 1, 1),
    )
    np.testing.assert_array_equal(sums, a.astype(np.float32) * np.float32(0.5) + b)
    assert count.tolist() == [10]


def test_wgpu_errors_name_the_problem():
    _need_gpu()
    with pytest.raises(GpuError, match="expected to be `u32`"):
        bad = "@compute @workgroup_size(1) fn main() { let x: u32 = 1.0; }"
        run_compute(bad, "main", storage_in=[], storage_out=[], workgroups=1)
    with pytest.raises(GpuError, match="entry point"):
        run_compute(
            WGSL_STORAGE_ONLY.replace("fn main", "fn other"),
            "main",
            storage_in=[],
            storage_out=[],
            workgroups=1,
        )


def test_glslang_errors_carry_the_compiler_message():
    _need_glslang()
    with pytest.raises(ShaderCompileError, match="undeclared_thing"):
        compile_glsl(GLSL.replace("params.scale", "undeclared_thing"))
    with pytest.raises(ShaderCompileError, match="Nope"):
        compile_hlsl(HLSL.replace("tex.Load", "tex.Nope"), "CSMain")


def test_glsl_defines_reach_the_preprocessor():
    _need_glslang()
    source = GLSL.replace("params.scale +", "params.scale * FACTOR +")
    with pytest.raises(ShaderCompileError):
        compile_glsl(source)
    assert compile_glsl(source, defines={"FACTOR": 2})[:4] == b"\x03\x02\x23\x07"


def test_spirv_instruction_count():
    _need_glslang()
    spirv = compile_glsl(GLSL)
    raw = spirv_instruction_count(spirv, optimize=False)
    body = spirv_instruction_count(spirv, optimize=False, body_only=True)
    assert 30 < raw < 2000, raw
    assert 0 < body < raw
    if shutil.which("spirv-dis"):  # one instruction per line of the disassembly
        text = subprocess.run(
            ["spirv-dis", "-"], input=spirv, capture_output=True, check=True
        ).stdout.decode()
        lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith(";")]
        assert raw == len(lines)
    _need_spirv_tools()
    optimized = spirv_instruction_count(spirv)
    assert 0 < optimized <= raw
    assert 0 < spirv_instruction_count(spirv, body_only=True) <= body
    hlsl = compile_hlsl(HLSL, "CSMain")
    assert 0 < spirv_instruction_count(hlsl) <= spirv_instruction_count(hlsl, optimize=False)
