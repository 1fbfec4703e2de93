// bonevat @VERSION@ bone-texture skinning, GLSL (@PROFILE@). Generated for bake "@NAME@", mode @MODE@.
//
// The host declares the bone texture, non-sRGB, no mipmaps, read with integer texel fetches:
//   OpenGL / WebGL2:           uniform highp sampler2D bv_bones;
//   Vulkan GLSL:               layout(set = 0, binding = 1) uniform texture2D bv_bones;
//                              (with #extension GL_EXT_samplerless_texture_functions : require)
// and calls bv_skin() with the vertex attributes of the encoded mesh:
//   COLOR_0 (UNORM8, linear, not sRGB) = weights w0..w2 and packed index i0,
//   TEXCOORD_1 (and TEXCOORD_2 for large skeletons) = packed bone indices, stored as float.
// Set BV_INTERPOLATE to 0 before including this file to fetch one frame instead of blending two.

#ifndef BV_INTERPOLATE
#define BV_INTERPOLATE 1
#endif
// Influence LOD: define BV_INFLUENCES as 2 or 1 to skin with the strongest 2 or 1 influences of each
// vertex (stored strongest first), renormalised; bonevat.json gives each mesh's error per count.
#ifndef BV_INFLUENCES
#define BV_INFLUENCES 4
#endif
// Row origin of the bone texture as the engine stores it: 1 (default) when texel row 0 is the EXR's
// first scanline (top-down: wgpu/WebGPU, Vulkan, D3D, Unreal, Godot); 0 when the engine stored the
// image bottom-up (three.js's EXRLoader, Unity, OpenGL uploads of bottom-first images).
#ifndef BV_ROW_ORIGIN_TOP
#define BV_ROW_ORIGIN_TOP 1
#endif
// Define BV_UNROLL as [[unroll]] (with GL_EXT_control_flow_attributes enabled) to unroll the
// four-influence loop for compilers that do not do it themselves.
#ifndef BV_UNROLL
#define BV_UNROLL
#endif

const int BV_HEIGHT = @HEIGHT@;
const int BV_BLOCK_WIDTH = @BLOCK_WIDTH@;
const int BV_TEXELS_PER_BONE = @TEXELS_PER_BONE@;
const int BV_SLOTS_PER_ROW = @SLOTS_PER_ROW@;  // bones in one texture line
const int BV_ROWS_PER_FRAME = @ROWS_PER_FRAME@;  // texture lines one frame spans
const int BV_PIVOT_ROW = 0;
const int BV_TEXTURE_ROWS = @TEXTURE_ROWS@;

// An EXR texel address (row 0 = first scanline) → the engine's texel address.
ivec2 bv_row_origin(ivec2 xy) {
#if BV_ROW_ORIGIN_TOP
    return xy;
#else
    return ivec2(xy.x, BV_TEXTURE_ROWS - 1 - xy.y);
#endif
}
const int BV_CLIPS = @CLIPS@;
const int BV_FIRST_ROW[BV_CLIPS] = int[BV_CLIPS](@FIRST_ROW@);
const int BV_FRAMES[BV_CLIPS] = int[BV_CLIPS](@FRAMES@);
const float BV_RATE[BV_CLIPS] = float[BV_CLIPS](@RATE@);
const float BV_DURATION[BV_CLIPS] = float[BV_CLIPS](@DURATION@);
const float BV_PERIOD[BV_CLIPS] = float[BV_CLIPS](@PERIOD@);

vec4 bv_fetch(int row, int bone, int k) {
    @ADDRESS@
    return texelFetch(bv_bones, bv_row_origin(ivec2(x, y)), 0);
}

// Clip-local time t (seconds) → texture rows of the two frames around it and the blend fraction.
void bv_frame(int clip, float t, bool loop, out int row_a, out int row_b, out float u) {
    int first = BV_FIRST_ROW[clip];
    int last = BV_FRAMES[clip] - 1;
    float period = BV_PERIOD[clip];
    row_a = first;
    row_b = first;
    u = 0.0;
    if (last < 1 || period <= 0.0) return;
    float local = loop ? t - period * floor(t / period) : clamp(t, 0.0, BV_DURATION[clip]);
    // held at the end: the last frame itself, not duration × rate rounded a hair below it
    float f = (loop || t < BV_DURATION[clip]) ? local * BV_RATE[clip] : float(last);
    int a = min(int(floor(f)), last);
    u = min(f - float(a), 1.0);
    int b = a < last ? a + 1 : (loop ? 0 : last);
    row_a = first + a;
    row_b = first + b;
}

// Per-instance playback: the clip's local time from the scene time, computed on the GPU.
float bv_clip_time(float time, float start, float speed) {
    return (time - start) * speed;
}

void bv_influences(vec4 color, vec2 uv1, vec2 uv2, out ivec4 bones, out vec4 weights) {
    weights = vec4(color.rgb, 1.0 - (color.r + color.g + color.b));
//#if compact7
    int x = int(uv1.x + 0.5);
    int y = int(uv1.y + 0.5);
    bones = ivec4(int(color.a * 255.0 + 0.5), x & 127, y & 127, ((x >> 7) << 4) | (y >> 7));
//#endif
//#if wide11
    bones = ivec4(int(uv1.x + 0.5), int(uv1.y + 0.5), int(uv2.x + 0.5), int(uv2.y + 0.5));
//#endif
}

vec3 bv_rotate(vec4 q, vec3 v) {
    vec3 t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

vec4 bv_texel(int row_a, int row_b, float u, int bone, int k) {
#if BV_INTERPOLATE
    return mix(bv_fetch(row_a, bone, k), bv_fetch(row_b, bone, k), u);
#else
    return bv_fetch(row_a, bone, k);
#endif
}

// Skin one vertex at clip-local time t. Normal and tangent (xyz) are rotated, not translated.
void bv_skin(vec3 position, vec3 normal, vec3 tangent, vec4 color, vec2 uv1, vec2 uv2,
             int clip, float t, bool loop,
             out vec3 out_position, out vec3 out_normal, out vec3 out_tangent) {
    ivec4 bones;
    vec4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
#if BV_INFLUENCES < 4
    float kept = weights[0];  // influence LOD: renormalise the strongest BV_INFLUENCES
    BV_UNROLL for (int i = 1; i < BV_INFLUENCES; ++i) kept += weights[i];
    weights /= kept;
#endif
    int row_a, row_b;
    float u;
    bv_frame(clip, t, loop, row_a, row_b, u);
    vec3 p = vec3(0.0), n = vec3(0.0), tg = vec3(0.0);
//#if lbs
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) {
        int bone = bones[i];
        float w = weights[i];
        vec4 motion = bv_texel(row_a, row_b, u, bone, 0);  // D(pivot) - pivot, uniform scale
        vec4 q = bv_texel(row_a, row_b, u, bone, 1);
        q *= inversesqrt(dot(q, q));
        vec3 pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        p += w * (motion.w * bv_rotate(q, position - pivot) + pivot + motion.xyz);
        n += w * bv_rotate(q, normal);
        tg += w * bv_rotate(q, tangent);
    }
//#endif
//#if matrix
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) {
        int bone = bones[i];
        float w = weights[i];
        vec4 r0 = bv_texel(row_a, row_b, u, bone, 0);
        vec4 r1 = bv_texel(row_a, row_b, u, bone, 1);
        vec4 r2 = bv_texel(row_a, row_b, u, bone, 2);
        vec3 pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        vec3 l = position - pivot;
        p += w * (vec3(dot(r0.xyz, l), dot(r1.xyz, l), dot(r2.xyz, l)) + pivot + vec3(r0.w, r1.w, r2.w));
        n += w * vec3(dot(r0.xyz, normal), dot(r1.xyz, normal), dot(r2.xyz, normal));
        tg += w * vec3(dot(r0.xyz, tangent), dot(r1.xyz, tangent), dot(r2.xyz, tangent));
    }
//#endif
//#if dqs
    vec4 real0 = bv_texel(row_a, row_b, u, bones[0], 0);
    vec4 br = weights[0] * real0;
    vec4 bd = weights[0] * bv_texel(row_a, row_b, u, bones[0], 1);
    BV_UNROLL for (int i = 1; i < BV_INFLUENCES; ++i) {
        vec4 real = bv_texel(row_a, row_b, u, bones[i], 0);
        vec4 dual = bv_texel(row_a, row_b, u, bones[i], 1);
        float w = dot(real, real0) < 0.0 ? -weights[i] : weights[i];  // antipodality fix vs the first
        br += w * real;
        bd += w * dual;
    }
    float inv = inversesqrt(dot(br, br));
    br *= inv;
    bd *= inv;
    p = bv_rotate(br, position) + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
    n = bv_rotate(br, normal);
    tg = bv_rotate(br, tangent);
//#endif
    out_position = p;
    out_normal = normalize(n);
    out_tangent = normalize(tg);
}

// --- crossfade ---
// Cross-fade between two clips: pose A (clip_a at t_a) and pose B (clip_b at t_b) are blended per
// bone with weight w (0: A, 1: B) before skinning, as bonevat.decode.pose_blend does.
// lbs: nlerp of the quaternions, B's sign-aligned to A's (the short arc), lerp of motion and scale.
// dqs: B's dual quaternion sign-aligned by its real part, then both parts lerp.
// matrix: the 3x4 rows lerp; the blended matrix is not rigid (see docs/shaders.md, "Cross-fades").
vec4 bv_pose_mix(int a0, int a1, float ua, int b0, int b1, float ub, float w, int bone, int k) {
    return mix(bv_texel(a0, a1, ua, bone, k), bv_texel(b0, b1, ub, bone, k), w);
}

void bv_skin_blend(vec3 position, vec3 normal, vec3 tangent, vec4 color, vec2 uv1, vec2 uv2,
                   int clip_a, float t_a, int clip_b, float t_b, float w, bool loop,
                   out vec3 out_position, out vec3 out_normal, out vec3 out_tangent) {
    ivec4 bones;
    vec4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
    int a0, a1, b0, b1;
    float ua, ub;
    bv_frame(clip_a, t_a, loop, a0, a1, ua);
    bv_frame(clip_b, t_b, loop, b0, b1, ub);
    vec3 p = vec3(0.0), n = vec3(0.0), tg = vec3(0.0);
//#if lbs
    BV_UNROLL for (int i = 0; i < 4; ++i) {
        int bone = bones[i];
        float wi = weights[i];
        vec4 motion = bv_pose_mix(a0, a1, ua, b0, b1, ub, w, bone, 0);  // D(pivot) - pivot, uniform scale
        vec4 qa = bv_texel(a0, a1, ua, bone, 1);
        vec4 qb = bv_texel(b0, b1, ub, bone, 1);
        if (dot(qa, qb) < 0.0) qb = -qb;  // the short arc
        vec4 q = mix(qa, qb, w);
        q *= inversesqrt(dot(q, q));
        vec3 pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        p += wi * (motion.w * bv_rotate(q, position - pivot) + pivot + motion.xyz);
        n += wi * bv_rotate(q, normal);
        tg += wi * bv_rotate(q, tangent);
    }
//#endif
//#if matrix
    BV_UNROLL for (int i = 0; i < 4; ++i) {
        int bone = bones[i];
        float wi = weights[i];
        vec4 r0 = bv_pose_mix(a0, a1, ua, b0, b1, ub, w, bone, 0);
        vec4 r1 = bv_pose_mix(a0, a1, ua, b0, b1, ub, w, bone, 1);
        vec4 r2 = bv_pose_mix(a0, a1, ua, b0, b1, ub, w, bone, 2);
        vec3 pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        vec3 l = position - pivot;
        p += wi * (vec3(dot(r0.xyz, l), dot(r1.xyz, l), dot(r2.xyz, l)) + pivot + vec3(r0.w, r1.w, r2.w));
        n += wi * vec3(dot(r0.xyz, normal), dot(r1.xyz, normal), dot(r2.xyz, normal));
        tg += wi * vec3(dot(r0.xyz, tangent), dot(r1.xyz, tangent), dot(r2.xyz, tangent));
    }
//#endif
//#if dqs
    vec4 br = vec4(0.0), bd = vec4(0.0), real0 = vec4(0.0);
    BV_UNROLL for (int i = 0; i < 4; ++i) {
        int bone = bones[i];
        vec4 ra = bv_texel(a0, a1, ua, bone, 0);
        vec4 rb = bv_texel(b0, b1, ub, bone, 0);
        vec4 db = bv_texel(b0, b1, ub, bone, 1);
        if (dot(ra, rb) < 0.0) {  // the short arc: B sign-aligned to A
            rb = -rb;
            db = -db;
        }
        vec4 real = mix(ra, rb, w);
        vec4 dual = mix(bv_texel(a0, a1, ua, bone, 1), db, w);
        if (i == 0) real0 = real;
        float wi = dot(real, real0) < 0.0 ? -weights[i] : weights[i];  // antipodality fix vs the first
        br += wi * real;
        bd += wi * dual;
    }
    float inv = inversesqrt(dot(br, br));
    br *= inv;
    bd *= inv;
    p = bv_rotate(br, position) + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
    n = bv_rotate(br, normal);
    tg = bv_rotate(br, tangent);
//#endif
    out_position = p;
    out_normal = normalize(n);
    out_tangent = normalize(tg);
}

// --- rootmotion ---
//#if root-extract
// Root motion (bake --root-motion extract): the bones hold the character in place; the clip's travel
// on the ground is a curve the engine moves the instance by (docs/shaders.md, "Root motion").
const int BV_ROOT_SLOT = @ROOT_SLOT@;
const float BV_ROOT_DX[BV_CLIPS] = float[BV_CLIPS](@ROOT_DX@);
const float BV_ROOT_DZ[BV_CLIPS] = float[BV_CLIPS](@ROOT_DZ@);
const float BV_ROOT_DYAW[BV_CLIPS] = float[BV_CLIPS](@ROOT_DYAW@);

// Root motion of a clip at clip-local time t within the current loop: (x, z, yaw). Apply it as
// p' = Ry(yaw) p + (x, 0, z) in model space (yaw in radians about +Y). Looping, a loop ends at the
// clip's displacement per loop: compose floor(t / period) of those before it (docs/shaders.md).
vec3 bv_root_motion(int clip, float t, bool loop) {
    int row_a, row_b;
    float u;
    bv_frame(clip, t, loop, row_a, row_b, u);
    float span = BV_RATE[clip] * BV_PERIOD[clip];
#if BV_INTERPOLATE
    float f = float(row_a - BV_FIRST_ROW[clip]) + u;
#else
    float f = float(row_a - BV_FIRST_ROW[clip]);
#endif
    float phase = (BV_FRAMES[clip] > 1 && span > 0.0) ? f / span : 0.0;
    vec3 e = bv_texel(row_a, row_b, u, BV_ROOT_SLOT, 0).xyz;
    return e + phase * vec3(BV_ROOT_DX[clip], BV_ROOT_DZ[clip], BV_ROOT_DYAW[clip]);
}
//#endif

// --- motionvectors ---
// Motion vectors (TAA, TSR, motion blur): the vertex skinned at t and at the previous frame's time
// t - dt, in one call. The influences and the pivots are read once; when both times fall in the
// same frame interval (the same rows: dt uniform, so every vertex takes the same branch) one pair
// of fetches serves both times with their two blend fractions, else the previous rows are fetched.

// One texel of a bone at both times: rows (row_a, row_b) at u now, (prev_a, prev_b) at prev_u before.
void bv_texel_motion(int row_a, int row_b, float u, int prev_a, int prev_b, float prev_u, int bone, int k,
                     out vec4 now, out vec4 prev) {
    vec4 a = bv_fetch(row_a, bone, k);
    vec4 pa = a;
    if (prev_a != row_a) pa = bv_fetch(prev_a, bone, k);
#if BV_INTERPOLATE
    vec4 b = bv_fetch(row_b, bone, k);
    vec4 pb = b;
    if (prev_a != row_a) pb = bv_fetch(prev_b, bone, k);
    now = mix(a, b, u);
    prev = mix(pa, pb, prev_u);
#else
    now = a;
    prev = pa;
#endif
}

// The per-influence point of each mode, as bv_skin computes it.
//#if lbs
vec3 bv_lbs_point(vec4 motion, vec4 q, vec3 pivot, vec3 position) {
    return motion.w * bv_rotate(q, position - pivot) + pivot + motion.xyz;
}
//#endif
//#if matrix
vec3 bv_matrix_point(vec4 r0, vec4 r1, vec4 r2, vec3 pivot, vec3 position) {
    vec3 l = position - pivot;
    return vec3(dot(r0.xyz, l), dot(r1.xyz, l), dot(r2.xyz, l)) + pivot + vec3(r0.w, r1.w, r2.w);
}
//#endif
//#if dqs
vec3 bv_dqs_point(vec4 br, vec4 bd, vec3 position) {
    return bv_rotate(br, position) + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
}
//#endif

// bv_skin at clip-local time t, plus the position at t - dt (the previous frame's clip time).
void bv_skin_motion(vec3 position, vec3 normal, vec3 tangent, vec4 color, vec2 uv1, vec2 uv2,
                    int clip, float t, float dt, bool loop,
                    out vec3 out_position, out vec3 out_previous_position, out vec3 out_normal,
                    out vec3 out_tangent) {
    ivec4 bones;
    vec4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
#if BV_INFLUENCES < 4
    float kept = weights[0];  // influence LOD, as bv_skin
    BV_UNROLL for (int i = 1; i < BV_INFLUENCES; ++i) kept += weights[i];
    weights /= kept;
#endif
    int row_a, row_b, prev_a, prev_b;
    float u, prev_u;
    bv_frame(clip, t, loop, row_a, row_b, u);
    bv_frame(clip, t - dt, loop, prev_a, prev_b, prev_u);
    vec3 p = vec3(0.0), pp = vec3(0.0), n = vec3(0.0), tg = vec3(0.0);
//#if lbs
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) {
        int bone = bones[i];
        float w = weights[i];
        vec4 motion, prev_motion, q, prev_q;
        bv_texel_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bone, 0, motion, prev_motion);
        bv_texel_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bone, 1, q, prev_q);
        q *= inversesqrt(dot(q, q));
        prev_q *= inversesqrt(dot(prev_q, prev_q));
        vec3 pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        p += w * bv_lbs_point(motion, q, pivot, position);
        pp += w * bv_lbs_point(prev_motion, prev_q, pivot, position);
        n += w * bv_rotate(q, normal);
        tg += w * bv_rotate(q, tangent);
    }
//#endif
//#if matrix
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) {
        int bone = bones[i];
        float w = weights[i];
        vec4 r0, r1, r2, s0, s1, s2;
        bv_texel_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bone, 0, r0, s0);
        bv_texel_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bone, 1, r1, s1);
        bv_texel_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bone, 2, r2, s2);
        vec3 pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        p += w * bv_matrix_point(r0, r1, r2, pivot, position);
        pp += w * bv_matrix_point(s0, s1, s2, pivot, position);
        n += w * vec3(dot(r0.xyz, normal), dot(r1.xyz, normal), dot(r2.xyz, normal));
        tg += w * vec3(dot(r0.xyz, tangent), dot(r1.xyz, tangent), dot(r2.xyz, tangent));
    }
//#endif
//#if dqs
    vec4 real0, prev_real0, dual0, prev_dual0;
    bv_texel_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones[0], 0, real0, prev_real0);
    bv_texel_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones[0], 1, dual0, prev_dual0);
    vec4 br = weights[0] * real0, bd = weights[0] * dual0;
    vec4 pbr = weights[0] * prev_real0, pbd = weights[0] * prev_dual0;
    BV_UNROLL for (int i = 1; i < BV_INFLUENCES; ++i) {
        vec4 real, prev_real, dual, prev_dual;
        bv_texel_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones[i], 0, real, prev_real);
        bv_texel_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones[i], 1, dual, prev_dual);
        float w = dot(real, real0) < 0.0 ? -weights[i] : weights[i];  // antipodality fix vs the first
        float pw = dot(prev_real, prev_real0) < 0.0 ? -weights[i] : weights[i];
        br += w * real;
        bd += w * dual;
        pbr += pw * prev_real;
        pbd += pw * prev_dual;
    }
    float inv = inversesqrt(dot(br, br));
    br *= inv;
    bd *= inv;
    float pinv = inversesqrt(dot(pbr, pbr));
    pbr *= pinv;
    pbd *= pinv;
    p = bv_dqs_point(br, bd, position);
    pp = bv_dqs_point(pbr, pbd, position);
    n = bv_rotate(br, normal);
    tg = bv_rotate(br, tangent);
//#endif
    out_position = p;
    out_previous_position = pp;
    out_normal = normalize(n);
    out_tangent = normalize(tg);
}
