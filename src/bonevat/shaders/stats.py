"""``bonevat shader-stats``: what each mode costs a vertex shader, measured on compiled SPIR-V.

Each mode's GLSL and HLSL vertex stage (the shipped library plus a minimal ``main``) is compiled
with glslang, loops unrolled and optimised with ``spirv-opt --loop-unroll -O``; then the texel
fetches (``OpImageFetch``) and the instructions of the function bodies are counted. Two baselines
compiled the same way stand beside them: matrix-palette skinning (engines' skinned meshes, 4 texels
per bone, no frame interpolation) and a classic vertex VAT with interpolation.
"""

from __future__ import annotations

from importlib import resources

from bonevat.shaders import specialize

OP_IMAGE_FETCH = 95

GLSL_MAIN = """
layout(location = 0) in vec3 position; layout(location = 1) in vec3 normal;
layout(location = 2) in vec4 tangent; layout(location = 3) in vec4 color;
layout(location = 4) in vec2 uv1; layout(location = 5) in vec2 uv2;
layout(set = 0, binding = 0) uniform Play { vec4 play; };  // time, start, speed, clip
layout(location = 0) out vec3 v_normal;
layout(location = 1) out vec3 v_tangent;
void main() {
    vec3 p, n, t;
    bv_skin(position, normal, tangent.xyz, color, uv1, uv2, int(play.w),
            bv_clip_time(play.x, play.y, play.z), true, p, n, t);
    v_normal = n;
    v_tangent = t;
    gl_Position = vec4(p, 1.0);
}
"""

HLSL_MAIN = """
cbuffer Play : register(b0) { float4 play; };
struct Out { float4 position : SV_Position; float3 normal : NORMAL; float3 tangent : TANGENT; };
Out main(float3 position : POSITION, float3 normal : NORMAL, float4 tangent : TANGENT,
         float4 color : COLOR0, float2 uv1 : TEXCOORD1, float2 uv2 : TEXCOORD2)
{
    Out o;
    float3 p, n, t;
    bv_skin(position, normal, tangent.xyz, color, uv1, uv2, (int)play.w,
            bv_clip_time(play.x, play.y, play.z), true, p, n, t);
    o.position = float4(p, 1.0);
    o.normal = n;
    o.tangent = t;
    return o;
}
"""


def _measure(spirv: bytes) -> tuple[int, int]:
    from bonevat.gpu.spirv import opcode_counts, optimize_spirv

    counts = opcode_counts(optimize_spirv(spirv, unroll=True))
    return counts.get(OP_IMAGE_FETCH, 0), sum(counts.values())


def _glsl(meta: dict, interpolate: bool, influences: int = 4) -> bytes:
    from bonevat.gpu.spirv import compile_glsl

    head = "#version 450\n#extension GL_EXT_samplerless_texture_functions : require\n"
    head += "#extension GL_EXT_control_flow_attributes : require\n#define BV_UNROLL [[unroll]]\n"
    head += "layout(set = 0, binding = 1) uniform texture2D bv_bones;\n"
    head += f"#define BV_INTERPOLATE {int(interpolate)}\n#define BV_INFLUENCES {influences}\n"
    return compile_glsl(head + specialize("glsl", meta) + GLSL_MAIN, stage="vert")


def _hlsl(meta: dict, interpolate: bool, influences: int = 4) -> bytes:
    from bonevat.gpu.spirv import compile_hlsl

    head = f"Texture2D<float4> bv_bones : register(t1);\n#define BV_INTERPOLATE {int(interpolate)}\n"
    head += f"#define BV_INFLUENCES {influences}\n"
    return compile_hlsl(head + specialize("hlsl", meta) + HLSL_MAIN, "main", stage="vert")


def _baseline(name: str) -> bytes:
    from bonevat.gpu.spirv import compile_glsl

    src = resources.files("bonevat.shaders").joinpath("baselines", name).read_text()
    return compile_glsl(
        "#version 450\n#extension GL_EXT_samplerless_texture_functions : require\n" + src, stage="vert"
    )


def _row(shader: str, language: str, interpolate: bool, fetches: int, instructions: int) -> dict:
    return {
        "shader": shader,
        "language": language,
        "interpolation": interpolate,
        "fetches": fetches,
        "instructions": instructions,
    }


def even_frames(meta: dict) -> dict:
    """The bake's metadata with every clip's frames even (no ``sections``): the shader as a bake
    without clips in sections specialises it."""
    out = dict(meta)
    out["clips"] = [{k: v for k, v in c.items() if k != "sections"} for c in meta["clips"]]
    return out


def sections_stats(meta_by_mode: dict[str, dict]) -> list[dict]:
    """Rows "bonevat MODE, frames in sections": the vertex stage of bakes with clips in sections
    (bonevat.json clips[].sections; the shader finds a clip's section among its constants),
    GLSL and HLSL, measured as :func:`shader_stats` does."""
    rows = []
    for mode, meta in meta_by_mode.items():
        if not any("sections" in c for c in meta["clips"]):
            raise ValueError(f"the {mode} bake has no clip in sections to measure")
        for interpolate in (True, False):
            for language, build in (("GLSL", _glsl), ("HLSL", _hlsl)):
                fetches, instructions = _measure(build(meta, interpolate))
                rows.append(
                    _row(f"bonevat {mode}, frames in sections", language, interpolate, fetches, instructions)
                )
    return rows


def sections_table(rows: list[dict]) -> str:
    return (
        "Frames in sections (`clips[].sections`, docs/frame-rates.md: bakes whose clips hold runs of key "
        "intervals with their own frames per key; the rows above are the same bakes with even frames):"
        "\n\n" + stats_table(rows)
    )


def shader_stats(meta_by_mode: dict[str, dict]) -> list[dict]:
    """Rows of the cost table: {shader, language, interpolation, fetches, instructions}."""
    rows = []
    for mode, meta in meta_by_mode.items():
        for interpolate in (True, False):
            for language, build in (("GLSL", _glsl), ("HLSL", _hlsl)):
                fetches, instructions = _measure(build(meta, interpolate))
                rows.append(_row(f"bonevat {mode}", language, interpolate, fetches, instructions))
    for label, name, interpolate in (
        ("matrix-palette skinning (engine skinned mesh)", "palette_skinning.glsl", False),
        ("classic vertex VAT", "vertex_vat.glsl", True),
    ):
        fetches, instructions = _measure(_baseline(name))
        rows.append(
            {
                "shader": label,
                "language": "GLSL",
                "interpolation": interpolate,
                "fetches": fetches,
                "instructions": instructions,
            }
        )
    return rows


def stats_table(rows: list[dict]) -> str:
    lines = [
        "| shader | language | frame interpolation | texel fetches / vertex | SPIR-V instructions |",
        "|---|---|---|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['shader']} | {r['language']} | {'yes' if r['interpolation'] else 'no'} | "
            f"{r['fetches']} | {r['instructions']} |"
        )
    return "\n".join(lines)


# --- crossfade ---

GLSL_BLEND_MAIN = GLSL_MAIN.replace(
    "uniform Play { vec4 play; };  // time, start, speed, clip",
    "uniform Play { vec4 play; vec4 fade; };  // time, start, speed, clip; start_b, speed_b, clip_b, w",
).replace(
    """    bv_skin(position, normal, tangent.xyz, color, uv1, uv2, int(play.w),
            bv_clip_time(play.x, play.y, play.z), true, p, n, t);""",
    """    bv_skin_blend(position, normal, tangent.xyz, color, uv1, uv2, int(play.w),
                  bv_clip_time(play.x, play.y, play.z), int(fade.z), bv_clip_time(play.x, fade.x, fade.y),
                  fade.w, true, p, n, t);""",
)
HLSL_BLEND_MAIN = HLSL_MAIN.replace(
    "cbuffer Play : register(b0) { float4 play; };",
    "cbuffer Play : register(b0) { float4 play; float4 fade; };",
).replace(
    """    bv_skin(position, normal, tangent.xyz, color, uv1, uv2, (int)play.w,
            bv_clip_time(play.x, play.y, play.z), true, p, n, t);""",
    """    bv_skin_blend(position, normal, tangent.xyz, color, uv1, uv2, (int)play.w,
                  bv_clip_time(play.x, play.y, play.z), (int)fade.z, bv_clip_time(play.x, fade.x, fade.y),
                  fade.w, true, p, n, t);""",
)


def crossfade_stats(meta_by_mode: dict[str, dict]) -> list[dict]:
    """Rows of the cost table for ``bv_skin_blend`` (shader "bonevat MODE cross-fade"), GLSL and
    HLSL, compiled and measured as :func:`shader_stats` does."""
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    if "bv_skin_blend(" not in GLSL_BLEND_MAIN or "bv_skin_blend(" not in HLSL_BLEND_MAIN:
        raise AssertionError("the cross-fade stats' vertex stages no longer call bv_skin_blend")
    rows = []
    for mode, meta in meta_by_mode.items():
        for interpolate in (True, False):
            head = "#version 450\n#extension GL_EXT_samplerless_texture_functions : require\n"
            head += "#extension GL_EXT_control_flow_attributes : require\n#define BV_UNROLL [[unroll]]\n"
            head += "layout(set = 0, binding = 1) uniform texture2D bv_bones;\n"
            head += f"#define BV_INTERPOLATE {int(interpolate)}\n"
            glsl = compile_glsl(head + specialize("glsl", meta) + GLSL_BLEND_MAIN, stage="vert")
            head = f"Texture2D<float4> bv_bones : register(t1);\n#define BV_INTERPOLATE {int(interpolate)}\n"
            hlsl = compile_hlsl(head + specialize("hlsl", meta) + HLSL_BLEND_MAIN, "main", stage="vert")
            for language, spirv in (("GLSL", glsl), ("HLSL", hlsl)):
                fetches, instructions = _measure(spirv)
                rows.append(_row(f"bonevat {mode} cross-fade", language, interpolate, fetches, instructions))
    return rows


# --- influencelod ---


def lod_stats(meta_by_mode: dict[str, dict], lods=(4, 2, 1)) -> list[dict]:
    """Rows of the influence-LOD table: {shader, language, influences, interpolation, fetches,
    instructions}, the library built with ``BV_INFLUENCES`` = each of ``lods``."""
    rows = []
    for mode, meta in meta_by_mode.items():
        for interpolate in (True, False):
            for language, build in (("GLSL", _glsl), ("HLSL", _hlsl)):
                for k in lods:
                    fetches, instructions = _measure(build(meta, interpolate, k))
                    rows.append(
                        {
                            "shader": f"bonevat {mode}",
                            "language": language,
                            "influences": k,
                            "interpolation": interpolate,
                            "fetches": fetches,
                            "instructions": instructions,
                        }
                    )
    return rows


def lod_table(rows: list[dict]) -> str:
    lines = [
        "Influence LOD (`BV_INFLUENCES`):",
        "",
        "| shader | language | influences | frame interpolation | texel fetches / vertex "
        "| SPIR-V instructions |",
        "|---|---|---:|---|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['shader']} | {r['language']} | {r['influences']} | "
            f"{'yes' if r['interpolation'] else 'no'} | {r['fetches']} | {r['instructions']} |"
        )
    return "\n".join(lines)


# --- rootpreview ---

GLSL_ROOT_MAIN = """
layout(set = 0, binding = 0) uniform Play { vec4 play; };  // time, start, speed, clip
void main() {
    gl_Position = vec4(bv_root_motion(int(play.w), bv_clip_time(play.x, play.y, play.z), true), 1.0);
}
"""

HLSL_ROOT_MAIN = """
cbuffer Play : register(b0) { float4 play; };
float4 main() : SV_Position
{
    return float4(bv_root_motion(BV_TEXTURE (int)play.w, bv_clip_time(play.x, play.y, play.z), true), 1.0);
}
"""


def root_motion_stats(meta_by_mode: dict[str, dict]) -> list[dict]:
    """Rows of the root-motion table: ``bv_root_motion`` alone (the curve an engine moves an
    instance by, once per vertex where it is evaluated in the vertex stage) for bakes made with
    ``--root-motion extract``, GLSL and HLSL, compiled and measured as :func:`shader_stats` does.
    {shader, language, interpolation, fetches, instructions}; shader "bonevat MODE root motion"."""
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    rows = []
    for mode, meta in meta_by_mode.items():
        if (meta.get("root_motion") or {}).get("mode") != "extract":
            raise ValueError(f"the {mode} bake has no extracted root motion to measure")
        for interpolate in (True, False):
            head = "#version 450\n#extension GL_EXT_samplerless_texture_functions : require\n"
            head += "#extension GL_EXT_control_flow_attributes : require\n#define BV_UNROLL [[unroll]]\n"
            head += "layout(set = 0, binding = 1) uniform texture2D bv_bones;\n"
            head += f"#define BV_INTERPOLATE {int(interpolate)}\n"
            glsl = compile_glsl(head + specialize("glsl", meta) + GLSL_ROOT_MAIN, stage="vert")
            head = f"Texture2D<float4> bv_bones : register(t1);\n#define BV_INTERPOLATE {int(interpolate)}\n"
            hlsl = compile_hlsl(head + specialize("hlsl", meta) + HLSL_ROOT_MAIN, "main", stage="vert")
            for language, spirv in (("GLSL", glsl), ("HLSL", hlsl)):
                fetches, instructions = _measure(spirv)
                rows.append(_row(f"bonevat {mode} root motion", language, interpolate, fetches, instructions))
    return rows


def root_motion_table(rows: list[dict]) -> str:
    return "Root motion (`bv_root_motion`, bakes with `--root-motion extract`):\n\n" + stats_table(rows)


# --- motionvectors ---
GLSL_MOTION_MAIN = """
layout(location = 0) in vec3 position; layout(location = 1) in vec3 normal;
layout(location = 2) in vec4 tangent; layout(location = 3) in vec4 color;
layout(location = 4) in vec2 uv1; layout(location = 5) in vec2 uv2;
layout(set = 0, binding = 0) uniform Play { vec4 play; vec4 motion; };  // time, start, speed, clip; dt
layout(location = 0) out vec3 v_normal;
layout(location = 1) out vec3 v_tangent;
layout(location = 2) out vec3 v_previous;
void main() {
    vec3 p, pp, n, t;
    bv_skin_motion(position, normal, tangent.xyz, color, uv1, uv2, int(play.w),
                   bv_clip_time(play.x, play.y, play.z), motion.x, true, p, pp, n, t);
    v_normal = n;
    v_tangent = t;
    v_previous = pp;
    gl_Position = vec4(p, 1.0);
}
"""

HLSL_MOTION_MAIN = """
cbuffer Play : register(b0) { float4 play; float4 motion; };
struct Out { float4 position : SV_Position; float3 normal : NORMAL; float3 tangent : TANGENT;
             float3 previous : TEXCOORD0; };
Out main(float3 position : POSITION, float3 normal : NORMAL, float4 tangent : TANGENT,
         float4 color : COLOR0, float2 uv1 : TEXCOORD1, float2 uv2 : TEXCOORD2)
{
    Out o;
    float3 p, pp, n, t;
    bv_skin_motion(position, normal, tangent.xyz, color, uv1, uv2, (int)play.w,
                   bv_clip_time(play.x, play.y, play.z), motion.x, true, p, pp, n, t);
    o.position = float4(p, 1.0);
    o.normal = n;
    o.tangent = t;
    o.previous = pp;
    return o;
}
"""

_OP_LABEL, _OP_BRANCH, _OP_BRANCH_CONDITIONAL, _OP_SWITCH = 248, 249, 250, 251
_OP_EXITS = {252, 253, 254, 255, 4416}  # Kill, Return, ReturnValue, Unreachable, TerminateInvocation


def path_fetches(spirv: bytes) -> tuple[int, int]:
    """(fewest, most) texel fetches along the paths through a module's one function, after
    inlining and unrolling (``spirv-opt --loop-unroll -O``): the fetches a vertex executes on its
    cheapest and on its dearest branch. Raises ValueError for a module whose control flow is not a
    single loop-free function."""
    from bonevat.gpu.spirv import _words, optimize_spirv

    words = _words(optimize_spirv(spirv, unroll=True))
    fetches: dict[int, int] = {}
    succ: dict[int, list[int]] = {}
    order: list[int] = []
    functions, block, i = 0, None, 5
    while i < len(words):
        length, opcode = words[i] >> 16, words[i] & 0xFFFF
        functions += opcode == 54
        if opcode == _OP_LABEL:
            block = words[i + 1]
            order.append(block)
            fetches[block], succ[block] = 0, []
        elif block is not None:
            if opcode == OP_IMAGE_FETCH:
                fetches[block] += 1
            elif opcode == _OP_BRANCH:
                succ[block] = [words[i + 1]]
            elif opcode == _OP_BRANCH_CONDITIONAL:
                succ[block] = [words[i + 2], words[i + 3]]
            elif opcode == _OP_SWITCH:
                succ[block] = [words[i + 2], *words[i + 4 : i + length : 2]]
            if opcode in (_OP_BRANCH, _OP_BRANCH_CONDITIONAL, _OP_SWITCH) or opcode in _OP_EXITS:
                block = None
        i += length
    if functions != 1:
        raise ValueError(f"expected one function after inlining, found {functions}")
    memo: dict[int, tuple[int, int]] = {}
    visiting: set[int] = set()

    def walk(b: int) -> tuple[int, int]:
        if b in memo:
            return memo[b]
        if b in visiting:
            raise ValueError("the control flow has a loop left after unrolling")
        visiting.add(b)
        ends = [walk(s) for s in succ[b]] or [(0, 0)]
        visiting.discard(b)
        memo[b] = (fetches[b] + min(e[0] for e in ends), fetches[b] + max(e[1] for e in ends))
        return memo[b]

    return walk(order[0])


def _glsl_motion(meta: dict, interpolate: bool) -> bytes:
    from bonevat.gpu.spirv import compile_glsl

    head = "#version 450\n#extension GL_EXT_samplerless_texture_functions : require\n"
    head += "#extension GL_EXT_control_flow_attributes : require\n#define BV_UNROLL [[unroll]]\n"
    head += "layout(set = 0, binding = 1) uniform texture2D bv_bones;\n"
    head += f"#define BV_INTERPOLATE {int(interpolate)}\n"
    return compile_glsl(head + specialize("glsl", meta) + GLSL_MOTION_MAIN, stage="vert")


def _hlsl_motion(meta: dict, interpolate: bool) -> bytes:
    from bonevat.gpu.spirv import compile_hlsl

    head = f"Texture2D<float4> bv_bones : register(t1);\n#define BV_INTERPOLATE {int(interpolate)}\n"
    return compile_hlsl(head + specialize("hlsl", meta) + HLSL_MOTION_MAIN, "main", stage="vert")


def motion_stats(meta_by_mode: dict[str, dict]) -> list[dict]:
    """Rows of the motion-vector cost table (bv_skin_motion): {shader, language, interpolation,
    fetches_shared (both times in one frame interval), fetches_two (in two), instructions}."""
    rows = []
    for mode, meta in meta_by_mode.items():
        for interpolate in (True, False):
            for language, build in (("GLSL", _glsl_motion), ("HLSL", _hlsl_motion)):
                spirv = build(meta, interpolate)
                shared, two = path_fetches(spirv)
                _, instructions = _measure(spirv)
                rows.append(
                    {
                        "shader": f"bonevat {mode} motion",
                        "language": language,
                        "interpolation": interpolate,
                        "fetches_shared": shared,
                        "fetches_two": two,
                        "instructions": instructions,
                    }
                )
    return rows


def motion_table(rows: list[dict]) -> str:
    lines = [
        "| shader | language | frame interpolation | fetches / vertex, t and t − dt in one frame interval "
        "| fetches / vertex, in two | SPIR-V instructions |",
        "|---|---|---|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['shader']} | {r['language']} | {'yes' if r['interpolation'] else 'no'} | "
            f"{r['fetches_shared']} | {r['fetches_two']} | {r['instructions']} |"
        )
    return "\n".join(lines)


# --- jointfade ---

GLSL_POSE_MAIN = GLSL_MAIN.replace(
    """    bv_skin(position, normal, tangent.xyz, color, uv1, uv2, int(play.w),
            bv_clip_time(play.x, play.y, play.z), true, p, n, t);""",
    "    bv_skin_pose(position, normal, tangent.xyz, color, uv1, uv2, int(play.w), p, n, t);",
)
HLSL_POSE_MAIN = HLSL_MAIN.replace(
    """    bv_skin(position, normal, tangent.xyz, color, uv1, uv2, (int)play.w,
            bv_clip_time(play.x, play.y, play.z), true, p, n, t);""",
    "    bv_skin_pose(position, normal, tangent.xyz, color, uv1, uv2, (uint)play.w, p, n, t);",
)


def joint_stats(meta_by_mode: dict[str, dict]) -> list[dict]:
    """Rows of the cost table for the joint-space fade: ``bv_skin_pose`` (the vertex stage of a
    fading instance, GLSL and HLSL; it reads the pose row, no frame interpolation) and the pose pass
    ``bv_pose_pass`` (HLSL compute, one invocation = one bone of one slot, as compiled: the bone's
    and its parent's worlds in both clips before the ancestor loop, the loop body once — a bone at
    depth d runs it d times, see docs/shader-stats.md)."""
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    if "bv_skin_pose(" not in GLSL_POSE_MAIN or "bv_skin_pose(" not in HLSL_POSE_MAIN:
        raise AssertionError("the joint-fade stats' vertex stages no longer call bv_skin_pose")
    rows = []
    for mode, meta in meta_by_mode.items():
        head = "#version 450\n#extension GL_EXT_samplerless_texture_functions : require\n"
        head += "#extension GL_EXT_control_flow_attributes : require\n#define BV_UNROLL [[unroll]]\n"
        head += "layout(set = 0, binding = 1) uniform texture2D bv_bones;\n"
        head += "layout(set = 0, binding = 2) uniform texture2D bv_pose;\n"
        glsl = compile_glsl(head + specialize("glsl", meta, joint="draw") + GLSL_POSE_MAIN, stage="vert")
        head = (
            "Texture2D<float4> bv_bones : register(t1);\nStructuredBuffer<float4> bv_pose : register(t2);\n"
        )
        hlsl = compile_hlsl(
            head + specialize("hlsl", meta, joint="draw") + HLSL_POSE_MAIN, "main", stage="vert"
        )
        for language, spirv, name in (
            ("GLSL", glsl, "bv_skin_pose"),
            ("HLSL", hlsl, "bv_skin_pose (pose row: StructuredBuffer loads, not fetches)"),
        ):
            fetches, instructions = _measure(spirv)
            rows.append(_row(f"bonevat {mode} {name}", language, False, fetches, instructions))
        for interpolate in (True, False):
            text = f"#define BV_INTERPOLATE {int(interpolate)}\n" + specialize("hlsl", meta, joint="pass")
            fetches, instructions = _measure(compile_hlsl(text, "bv_pose_pass"))
            rows.append(
                _row(
                    f"bonevat {mode} bv_pose_pass (per invocation, loop body once)",
                    "HLSL",
                    interpolate,
                    fetches,
                    instructions,
                )
            )
    return rows
