"""Compute-shader entry points around the skinning library: skin every vertex of a mesh at once.

Used by the tests to run each language's shader on a real driver, and usable as GPU pre-skinning.
Bindings follow :mod:`bonevat.gpu.compute`: 0 uniform ``(time, clip, loop, count)`` as four
floats, 1 the bone texture, 2..6 the vertex inputs (position, normal, tangent, colour, uv1|uv2, each
an array of vec4), 7..9 the outputs (position, normal, tangent, vec4 each).
"""

from __future__ import annotations

import numpy as np

from bonevat.shaders import specialize

INPUTS = ("in_pos", "in_nrm", "in_tan", "in_col", "in_uv")
OUTPUTS = ("out_pos", "out_nrm", "out_tan")
WORKGROUP = 64
#: The vertex inputs a kernel passes to the library's skinning functions, for vertex ``i``.
_VERTEX = "in_pos[i].xyz, in_nrm[i].xyz, in_tan[i].xyz, in_col[i], in_uv[i].xy, in_uv[i].zw"


def _wgsl_bindings(params: str, outputs=OUTPUTS) -> str:
    """WGSL declarations of the harness's bindings, the uniform being ``struct Params { params }``."""
    return "\n".join(
        [
            f"struct Params {{ {params} }}",
            "@group(0) @binding(0) var<uniform> params: Params;",
            "@group(0) @binding(1) var bv_bones: texture_2d<f32>;",
        ]
        + [
            f"@group(0) @binding({2 + i}) var<storage, read> {n}: array<vec4<f32>>;"
            for i, n in enumerate(INPUTS)
        ]
        + [
            f"@group(0) @binding({7 + i}) var<storage, read_write> {n}: array<vec4<f32>>;"
            for i, n in enumerate(outputs)
        ]
    )


def _glsl_bindings(uniform: str, defines: dict, outputs=OUTPUTS) -> str:
    """GLSL 4.50 declarations of the harness's bindings (``uniform Params { uniform }``) and defines."""
    return "\n".join(
        [
            "#version 450",
            "#extension GL_EXT_samplerless_texture_functions : require",
            f"layout(local_size_x = {WORKGROUP}) in;",
            f"layout(set = 0, binding = 0) uniform Params {{ {uniform} }};",
            "layout(set = 0, binding = 1) uniform texture2D bv_bones;",
        ]
        + [
            f"layout(set = 0, binding = {2 + i}, std430) readonly buffer B{i} {{ vec4 {n}[]; }};"
            for i, n in enumerate(INPUTS)
        ]
        + [
            f"layout(set = 0, binding = {7 + i}, std430) buffer O{i} {{ vec4 {n}[]; }};"
            for i, n in enumerate(outputs)
        ]
        + [f"#define {k} {v}" for k, v in defines.items()]
    )


def _hlsl_bindings(uniform: str, defines: dict, outputs=OUTPUTS) -> str:
    """HLSL declarations of the harness's bindings (``cbuffer Params { uniform }``) and defines."""
    return "\n".join(
        [
            f"cbuffer Params : register(b0) {{ {uniform} }};",
            "Texture2D<float4> bv_bones : register(t1);",
        ]
        + [f"StructuredBuffer<float4> {n} : register(t{2 + i});" for i, n in enumerate(INPUTS)]
        + [f"RWStructuredBuffer<float4> {n} : register(u{7 + i});" for i, n in enumerate(outputs)]
        + [f"#define {k} {v}" for k, v in defines.items()]
    )


def _wgsl_library(
    meta: dict, interpolate: bool, influences: int, row_origin_top: bool = True, bind_table: bool = True
) -> str:
    """The bake's WGSL library with its switches (WGSL constants, not defines) set."""
    lib = specialize("wgsl", meta, bind_table)
    if not row_origin_top:  # the texture as an engine that stores images bottom-up holds it
        lib = lib.replace("const BV_ROW_ORIGIN_TOP: bool = true;", "const BV_ROW_ORIGIN_TOP: bool = false;")
    if not interpolate:
        lib = lib.replace("const BV_INTERPOLATE: bool = true;", "const BV_INTERPOLATE: bool = false;")
    return lib.replace("const BV_INFLUENCES: i32 = 4;", f"const BV_INFLUENCES: i32 = {influences};")


def _defines(interpolate: bool, influences: int, row_origin_top: bool | None = None) -> dict:
    out = {"BV_INTERPOLATE": int(interpolate)}
    if row_origin_top is not None:
        out["BV_ROW_ORIGIN_TOP"] = int(row_origin_top)
    return {**out, "BV_INFLUENCES": influences}


def _entry(language: str, count: str, body: str) -> str:
    """The compute entry ``main`` of ``language``: invocation ``i`` runs ``body`` (statements, each
    line indented four spaces) when ``i`` is below the uniform's ``count`` member."""
    if language == "wgsl":
        return f"""
@compute @workgroup_size({WORKGROUP})
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {{
    let i = gid.x;
    if (i >= u32({count})) {{
        return;
    }}
{body}}}
"""
    if language == "glsl":
        return f"""
void main() {{
    uint i = gl_GlobalInvocationID.x;
    if (i >= uint({count})) return;
{body}}}
"""
    if language == "hlsl":
        return f"""
[numthreads({WORKGROUP}, 1, 1)]
void main(uint3 id : SV_DispatchThreadID)
{{
    uint i = id.x;
    if (i >= (uint){count})
        return;
{body}}}
"""
    raise ValueError(f"unknown shader language {language!r}")


def _query_library(
    language: str, meta: dict, interpolate: bool, bind_table: bool = True, binds: str = ""
) -> str:
    """The bake's library of ``language`` with its interpolation switch, after ``binds`` (source that
    replaces the constant bind table when ``bind_table`` is false)."""
    if language == "wgsl":
        return binds + _wgsl_library(meta, interpolate, 4, bind_table=bind_table)
    return f"#define BV_INTERPOLATE {int(interpolate)}\n{binds}{specialize(language, meta, bind_table)}"


def _per_query_kernel(
    language: str, library: str, *, fields: tuple, query: str, out: str, body: dict, out_binding: int = 3
) -> str:
    """A compute kernel running ``body[language]`` once per query ``i`` below the uniform's count.

    Binding 0 is the uniform, four floats (named ``fields`` in WGSL; ``params`` elsewhere, where
    ``fields.index("count")`` picks its component), 1 the bone texture, 2 the queries ``query[]`` and
    ``out_binding`` the results ``out[]``, a vec4 each.
    """
    count = "xyzw"[fields.index("count")]
    if language == "wgsl":
        members = ", ".join(f"{name}: f32" for name in fields)
        return f"""struct Params {{ {members} }}
@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var bv_bones: texture_2d<f32>;
@group(0) @binding(2) var<storage, read> {query}: array<vec4<f32>>;
@group(0) @binding({out_binding}) var<storage, read_write> {out}: array<vec4<f32>>;
{library}{_entry(language, "params.count", body[language])}"""
    if language == "glsl":
        return f"""#version 450
#extension GL_EXT_samplerless_texture_functions : require
layout(local_size_x = {WORKGROUP}) in;
layout(set = 0, binding = 0) uniform Params {{ vec4 params; }};
layout(set = 0, binding = 1) uniform texture2D bv_bones;
layout(set = 0, binding = 2, std430) readonly buffer B0 {{ vec4 {query}[]; }};
layout(set = 0, binding = {out_binding}, std430) buffer O0 {{ vec4 {out}[]; }};
{library}{_entry(language, f"params.{count}", body[language])}"""
    if language == "hlsl":
        return f"""cbuffer Params : register(b0) {{ float4 params; }};
Texture2D<float4> bv_bones : register(t1);
StructuredBuffer<float4> {query} : register(t2);
RWStructuredBuffer<float4> {out} : register(u{out_binding});
{library}{_entry(language, f"params.{count}", body[language])}"""
    raise ValueError(f"unknown shader language {language!r}")


def wgsl_kernel(
    meta: dict, interpolate: bool = True, row_origin_top: bool = True, influences: int = 4
) -> str:
    lib = _wgsl_library(meta, interpolate, influences, row_origin_top)
    decl = _wgsl_bindings("time: f32, clip: f32, do_loop: f32, count: f32")
    main = _entry(
        "wgsl",
        "params.count",
        f"""    let s = bv_skin({_VERTEX},
                    i32(params.clip), params.time, params.do_loop > 0.5);
    out_pos[i] = vec4<f32>(s.position, 1.0);
    out_nrm[i] = vec4<f32>(s.normal, 0.0);
    out_tan[i] = vec4<f32>(s.tangent, in_tan[i].w);
""",
    )
    return decl + "\n" + lib + main


def glsl_kernel(
    meta: dict, interpolate: bool = True, row_origin_top: bool = True, influences: int = 4
) -> str:
    decl = _glsl_bindings("vec4 params;", _defines(interpolate, influences, row_origin_top))
    main = _entry(
        "glsl",
        "params.w",
        """    vec3 p, n, t;
    bv_skin(in_pos[i].xyz, in_nrm[i].xyz, in_tan[i].xyz, in_col[i], in_uv[i].xy, in_uv[i].zw,
            int(params.y), params.x, params.z > 0.5, p, n, t);
    out_pos[i] = vec4(p, 1.0);
    out_nrm[i] = vec4(n, 0.0);
    out_tan[i] = vec4(t, in_tan[i].w);
""",
    )
    return decl + "\n" + specialize("glsl", meta) + main


def hlsl_kernel(
    meta: dict, interpolate: bool = True, row_origin_top: bool = True, influences: int = 4
) -> str:
    decl = _hlsl_bindings("float4 params;", _defines(interpolate, influences, row_origin_top))
    main = _entry(
        "hlsl",
        "params.w",
        """    float3 p, n, t;
    bv_skin(in_pos[i].xyz, in_nrm[i].xyz, in_tan[i].xyz, in_col[i], in_uv[i].xy, in_uv[i].zw,
            (int)params.y, params.x, params.z > 0.5, p, n, t);
    out_pos[i] = float4(p, 1.0);
    out_nrm[i] = float4(n, 0.0);
    out_tan[i] = float4(t, in_tan[i].w);
""",
    )
    return decl + "\n" + specialize("hlsl", meta) + main


# --- crossfade ---
# Kernels around bv_skin_blend: the uniform gains a second vec4 (t_b, clip_b, w, 0) after
# (time, clip, loop, count), each member 16-byte aligned so WGSL, std140 and HLSL packing agree.


def _swap(text: str, old: str, new: str) -> str:
    if old not in text:
        raise AssertionError(f"kernel text changed: {old!r} not found")
    return text.replace(old, new)


def wgsl_blend_kernel(meta: dict, interpolate: bool = True, row_origin_top: bool = True) -> str:
    text = wgsl_kernel(meta, interpolate, row_origin_top)
    text = _swap(
        text,
        "struct Params { time: f32, clip: f32, do_loop: f32, count: f32 }",
        "struct Params { time: f32, clip: f32, do_loop: f32, count: f32,\n"
        "                t_b: f32, clip_b: f32, w: f32, pad: f32 }",
    )
    return _swap(
        text,
        "i32(params.clip), params.time, params.do_loop > 0.5);",
        "i32(params.clip), params.time, i32(params.clip_b), params.t_b, params.w,\n"
        "                    params.do_loop > 0.5);",
    ).replace("let s = bv_skin(", "let s = bv_skin_blend(")


def glsl_blend_kernel(meta: dict, interpolate: bool = True, row_origin_top: bool = True) -> str:
    text = glsl_kernel(meta, interpolate, row_origin_top)
    text = _swap(text, "uniform Params { vec4 params; };", "uniform Params { vec4 params; vec4 blend; };")
    text = _swap(text, "    bv_skin(in_pos", "    bv_skin_blend(in_pos")
    return _swap(
        text,
        "int(params.y), params.x, params.z > 0.5,",
        "int(params.y), params.x, int(blend.y), blend.x, blend.z, params.z > 0.5,",
    )


def hlsl_blend_kernel(meta: dict, interpolate: bool = True, row_origin_top: bool = True) -> str:
    text = hlsl_kernel(meta, interpolate, row_origin_top)
    text = _swap(text, "{ float4 params; };", "{ float4 params; float4 blend; };")
    text = _swap(text, "    bv_skin(in_pos", "    bv_skin_blend(in_pos")
    return _swap(
        text,
        "(int)params.y, params.x, params.z > 0.5,",
        "(int)params.y, params.x, (int)blend.y, blend.x, blend.z, params.z > 0.5,",
    )


# --- jointfade ---
# The joint-space fade in two dispatches: ``bv_pose_pass`` (the bake's library with its pass part,
# bindings 1 bone texture, 2 skeleton table, 3 fades, 4 pose rows: :func:`pose_pass_shader`), then a
# skinning kernel whose vertices read the pose rows through ``bv_skin_pose``: inputs 2..6 as above,
# 7 the pose rows (read-only), outputs 8..10 (every vertex of slot 0, then of slot 1, …); the uniform
# (slots, 0, 0, count).
POSE_INPUTS = (*INPUTS, "bv_pose")


def pose_pass_shader(language: str, meta: dict) -> str:
    """The pose pass of ``language`` ("wgsl" or "hlsl") for a bake: the library with its pass
    part (``bv_pose_pass``, its bindings declared); HLSL: a compute shader, entry ``bv_pose_pass``."""
    return specialize(language, meta, joint="pass")


def wgsl_pose_kernel(meta: dict) -> str:
    lib = specialize("wgsl", meta, joint="draw")
    decl = "\n".join(
        [
            "struct Params { slots: f32, pad0: f32, pad1: f32, count: f32 }",
            "@group(0) @binding(0) var<uniform> params: Params;",
            "@group(0) @binding(1) var bv_bones: texture_2d<f32>;",
        ]
        + [
            f"@group(0) @binding({2 + i}) var<storage, read> {n}: array<vec4<f32>>;"
            for i, n in enumerate(POSE_INPUTS)
        ]
        + [
            f"@group(0) @binding({2 + len(POSE_INPUTS) + i}) var<storage, read_write> {n}: array<vec4<f32>>;"
            for i, n in enumerate(OUTPUTS)
        ]
    )
    main = f"""
@compute @workgroup_size({WORKGROUP})
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {{
    let o = gid.x;  // vertex i of slot o / count
    if (o >= u32(params.count * params.slots)) {{
        return;
    }}
    let i = o % u32(params.count);
    let s = bv_skin_pose(in_pos[i].xyz, in_nrm[i].xyz, in_tan[i].xyz, in_col[i], in_uv[i].xy, in_uv[i].zw,
                         i32(o / u32(params.count)));
    out_pos[o] = vec4<f32>(s.position, 1.0);
    out_nrm[o] = vec4<f32>(s.normal, 0.0);
    out_tan[o] = vec4<f32>(s.tangent, in_tan[i].w);
}}
"""
    return decl + "\n" + lib + main


def glsl_pose_kernel(meta: dict) -> str:
    """bv_skin_pose in GLSL 4.50: the pose rows are the kernel's texture (binding 1, width
    BV_JOINTS × texels per bone, one row per slot), read as ``bv_pose``; the skin reads no other texel."""
    decl = _glsl_bindings("vec4 params;", {"bv_pose": "bv_bones"})
    main = """
void main() {
    uint o = gl_GlobalInvocationID.x;
    uint count = uint(params.w);
    if (o >= count * uint(params.x)) return;
    uint i = o % count;
    vec3 p, n, t;
    bv_skin_pose(in_pos[i].xyz, in_nrm[i].xyz, in_tan[i].xyz, in_col[i], in_uv[i].xy, in_uv[i].zw,
                 int(o / count), p, n, t);
    out_pos[o] = vec4(p, 1.0);
    out_nrm[o] = vec4(n, 0.0);
    out_tan[o] = vec4(t, in_tan[i].w);
}
"""
    return decl + "\n" + specialize("glsl", meta, joint="draw") + main


def hlsl_pose_kernel(meta: dict) -> str:
    """bv_skin_pose in HLSL: the pose rows a StructuredBuffer at t7, outputs u8..u10 (as WGSL's)."""
    decl = "\n".join(
        [
            "cbuffer Params : register(b0) { float4 params; };",
            "Texture2D<float4> bv_bones : register(t1);",
        ]
        + [f"StructuredBuffer<float4> {n} : register(t{2 + i});" for i, n in enumerate(POSE_INPUTS)]
        + [
            f"RWStructuredBuffer<float4> {n} : register(u{2 + len(POSE_INPUTS) + i});"
            for i, n in enumerate(OUTPUTS)
        ]
    )
    main = f"""
[numthreads({WORKGROUP}, 1, 1)]
void main(uint3 id : SV_DispatchThreadID)
{{
    uint o = id.x;
    uint count = (uint)params.w;
    if (o >= count * (uint)params.x)
        return;
    uint i = o % count;
    float3 p, n, t;
    bv_skin_pose(in_pos[i].xyz, in_nrm[i].xyz, in_tan[i].xyz, in_col[i], in_uv[i].xy, in_uv[i].zw, o / count,
                 p, n, t);
    out_pos[o] = float4(p, 1.0);
    out_nrm[o] = float4(n, 0.0);
    out_tan[o] = float4(t, in_tan[i].w);
}}
"""
    return decl + "\n" + specialize("hlsl", meta, joint="draw") + main


# --- rootmotion ---
#: Root-motion kernels: binding 0 uniform ``(clip, loop, count, 0)`` as four floats, 1 the bone
#: texture, 2 the times (one per invocation, in x of a vec4), 3 the output (x, z, yaw, 0) per time:
#: ``bv_root_motion`` of a bake made with ``--root-motion extract``.

_ROOT_MOTION = {
    "wgsl": "    let t = in_time[i].x;\n"
    "    out_root[i] = vec4<f32>(bv_root_motion(i32(params.clip), t, params.do_loop > 0.5), 0.0);\n",
    "glsl": "    out_root[i] = vec4(bv_root_motion(int(params.x), in_time[i].x, params.y > 0.5), 0.0);\n",
    "hlsl": "    out_root[i] = float4(bv_root_motion((int)params.x, in_time[i].x, params.y > 0.5), 0.0);\n",
}


def root_motion_kernel(language: str, meta: dict, interpolate: bool = True) -> str:
    """Source of a compute kernel writing ``bv_root_motion(clip, times[i], loop)`` for every i."""
    if language not in _ROOT_MOTION:
        raise ValueError(f"unknown shader language {language!r}")
    return _per_query_kernel(
        language,
        _query_library(language, meta, interpolate),
        fields=("clip", "do_loop", "count", "pad"),
        query="in_time",
        out="out_root",
        body=_ROOT_MOTION,
    )


# --- motionvectors ---
#: Motion kernels (bv_skin_motion): the uniform is two vec4s, ``(time, clip, loop, count)`` and
#: ``(dt, 0, 0, 0)`` (each member 16-byte aligned, so every language lays it out alike); bindings 7..10
#: are the position, previous position, normal and tangent outputs.
MOTION_OUTPUTS = ("out_pos", "out_prev", "out_nrm", "out_tan")


def wgsl_motion_kernel(meta: dict, interpolate: bool = True, influences: int = 4) -> str:
    lib = _wgsl_library(meta, interpolate, influences)
    decl = _wgsl_bindings("time: f32, clip: f32, do_loop: f32, count: f32, dt: vec4<f32>", MOTION_OUTPUTS)
    main = _entry(
        "wgsl",
        "params.count",
        f"""    let s = bv_skin_motion({_VERTEX},
                           i32(params.clip), params.time, params.dt.x, params.do_loop > 0.5);
    out_pos[i] = vec4<f32>(s.position, 1.0);
    out_prev[i] = vec4<f32>(s.previous_position, 1.0);
    out_nrm[i] = vec4<f32>(s.normal, 0.0);
    out_tan[i] = vec4<f32>(s.tangent, in_tan[i].w);
""",
    )
    return decl + "\n" + lib + main


def glsl_motion_kernel(meta: dict, interpolate: bool = True, influences: int = 4) -> str:
    decl = _glsl_bindings("vec4 params; vec4 motion;", _defines(interpolate, influences), MOTION_OUTPUTS)
    main = _entry(
        "glsl",
        "params.w",
        """    vec3 p, pp, n, t;
    bv_skin_motion(in_pos[i].xyz, in_nrm[i].xyz, in_tan[i].xyz, in_col[i], in_uv[i].xy, in_uv[i].zw,
                   int(params.y), params.x, motion.x, params.z > 0.5, p, pp, n, t);
    out_pos[i] = vec4(p, 1.0);
    out_prev[i] = vec4(pp, 1.0);
    out_nrm[i] = vec4(n, 0.0);
    out_tan[i] = vec4(t, in_tan[i].w);
""",
    )
    return decl + "\n" + specialize("glsl", meta) + main


def hlsl_motion_kernel(meta: dict, interpolate: bool = True, influences: int = 4) -> str:
    decl = _hlsl_bindings("float4 params; float4 motion;", _defines(interpolate, influences), MOTION_OUTPUTS)
    main = _entry(
        "hlsl",
        "params.w",
        """    float3 p, pp, n, t;
    bv_skin_motion(in_pos[i].xyz, in_nrm[i].xyz, in_tan[i].xyz, in_col[i], in_uv[i].xy, in_uv[i].zw,
                   (int)params.y, params.x, motion.x, params.z > 0.5, p, pp, n, t);
    out_pos[i] = float4(p, 1.0);
    out_prev[i] = float4(pp, 1.0);
    out_nrm[i] = float4(n, 0.0);
    out_tan[i] = float4(t, in_tan[i].w);
""",
    )
    return decl + "\n" + specialize("hlsl", meta) + main


# --- sockets ---
#: Socket kernels (bv_bone_transform): binding 0 uniform ``(count, 0, 0, 0)`` as four floats, 1 the
#: bone texture, 2 the queries ``(bone, clip, t, loop)`` one vec4 per invocation (loop 1 or 0), 3 the
#: output: G's four columns per query (vec4 each, G[4 i + j] column j of query i).


def bind_columns(meta: dict) -> np.ndarray:
    """Every bone's bind matrix (bonevat.json bones[].bind) as four float32 columns, bone after
    bone: the buffer a kernel of ``bone_transform_kernel(..., bind_table=False)`` reads."""
    return np.array([np.array(b["bind"], np.float64).T for b in meta["bones"]], np.float32).reshape(-1, 4)


#: bv_bone_transform per query, each language: G's four columns (HLSL's result holds G's rows, so
#: its transpose is written; the buffer of binds holds their columns, which HLSL's float4x4(a, b, c, d)
#: takes as rows, as the library's "transposed" BV_BIND table holds them).
_BONE_TRANSFORM = {
    "wgsl": """    let q = in_query[i];
    let g = bv_bone_transform(i32(q.x), i32(q.y), q.z, q.w > 0.5);
    for (var j = 0u; j < 4u; j++) {
        out_g[4u * i + j] = g[j];
    }
""",
    "glsl": """    vec4 q = in_query[i];
    mat4 g = bv_bone_transform(int(q.x), int(q.y), q.z, q.w > 0.5);
    for (uint j = 0u; j < 4u; ++j) out_g[4u * i + j] = g[j];
""",
    "hlsl": """    float4 q = in_query[i];
    float4x4 g = transpose(bv_bone_transform((uint)q.x, (int)q.y, q.z, q.w > 0.5));
    for (uint j = 0; j < 4; ++j)
        out_g[4 * i + j] = g[j];
""",
}
#: The bind matrices from a storage buffer at binding 3 (``bind_table=False``), each language.
_BIND_BUFFER = {
    "wgsl": """@group(0) @binding(3) var<storage, read> in_bind: array<vec4<f32>>;
fn bv_bind(bone: i32) -> mat4x4<f32> {
    let k = 4 * bone;
    return mat4x4<f32>(in_bind[k], in_bind[k + 1], in_bind[k + 2], in_bind[k + 3]);
}
""",
    "glsl": """layout(set = 0, binding = 3, std430) readonly buffer B1 { vec4 in_bind[]; };
mat4 bv_bind(int bone) {
    return mat4(in_bind[4 * bone], in_bind[4 * bone + 1], in_bind[4 * bone + 2], in_bind[4 * bone + 3]);
}
""",
    "hlsl": """StructuredBuffer<float4> in_bind : register(t3);
float4x4 bv_bind(uint bone)
{
    return float4x4(in_bind[4 * bone], in_bind[4 * bone + 1], in_bind[4 * bone + 2], in_bind[4 * bone + 3]);
}
""",
}


def bone_transform_kernel(
    language: str, meta: dict, interpolate: bool = True, bind_table: bool = True
) -> str:
    """Source of a compute kernel writing ``bv_bone_transform(bone, clip, t, loop)`` for every query.
    ``bind_table=False``: the library without its constant bind table, the kernel's ``bv_bind``
    reading the matrices from a storage buffer (binding 3, :func:`bind_columns`; the output at 4)."""
    if language not in _BONE_TRANSFORM:
        raise ValueError(f"unknown shader language {language!r}")
    binds = "" if bind_table else _BIND_BUFFER[language]
    return _per_query_kernel(
        language,
        _query_library(language, meta, interpolate, bind_table, binds),
        fields=("count", "pad0", "pad1", "pad2"),
        query="in_query",
        out="out_g",
        body=_BONE_TRANSFORM,
        out_binding=3 if bind_table else 4,
    )
