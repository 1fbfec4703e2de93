// bonevat @VERSION@ bone-texture skinning, HLSL (Unity include, Unreal Custom node, D3D/Vulkan).
// Generated for bake "@NAME@", mode @MODE@.
//
// Declare the bone texture before including this file (non-sRGB, no mipmaps, no compression;
// it is read with Load, so filtering does not matter):
//   Texture2D<float4> bv_bones;
// or define BV_TEXTURE_PARAMETER 1 to pass it as the first argument of bv_skin() instead (Unreal's
// Custom node and Unity's Custom Function node hand textures to functions, not to globals).
// Call bv_skin() with the encoded mesh's attributes: COLOR_0 (linear, not sRGB) = weights
// w0..w2 and packed index i0; TEXCOORD_1 (and TEXCOORD_2 for large skeletons) = packed indices.
// Define BV_INTERPOLATE 0 before including to fetch one frame instead of blending two.

#ifndef BV_INTERPOLATE
#define BV_INTERPOLATE 1
#endif
// Influence LOD: define BV_INFLUENCES as 2 or 1 to skin with the strongest 2 or 1 influences of each
// vertex (stored strongest first), renormalised; bonevat.json gives each mesh's error per count.
#ifndef BV_INFLUENCES
#define BV_INFLUENCES 4
#endif
// Row origin of the bone texture as the engine stores it: 1 (default) when texel row 0 is the EXR's
// first scanline (top-down: D3D, Unreal); 0 when the engine stored the image bottom-up (Unity).
#ifndef BV_ROW_ORIGIN_TOP
#define BV_ROW_ORIGIN_TOP 1
#endif

// 1 when the engine's mesh importer wrote 1 − v for every TEXCOORD_n (Unity's glTF importers):
// the packed indices are read back as 1 − v.
#ifndef BV_UV_FLIP_V
#define BV_UV_FLIP_V 0
#endif
#ifndef BV_TEXTURE_PARAMETER
#define BV_TEXTURE_PARAMETER 0
#endif
#if BV_TEXTURE_PARAMETER
#define BV_TEXTURE_IN Texture2D<float4> bv_bones,
#define BV_TEXTURE bv_bones,
#else
#define BV_TEXTURE_IN
#define BV_TEXTURE
#endif

static const int BV_HEIGHT = @HEIGHT@;
static const int BV_BLOCK_WIDTH = @BLOCK_WIDTH@;
static const int BV_TEXELS_PER_BONE = @TEXELS_PER_BONE@;
static const int BV_SLOTS_PER_ROW = @SLOTS_PER_ROW@;  // bones in one texture line
static const int BV_ROWS_PER_FRAME = @ROWS_PER_FRAME@;  // texture lines one frame spans
static const int BV_PIVOT_ROW = 0;
static const int BV_TEXTURE_ROWS = @TEXTURE_ROWS@;
static const int BV_FIRST_ROW[@CLIPS@] = {@FIRST_ROW@};
static const int BV_FRAMES[@CLIPS@] = {@FRAMES@};
static const float BV_RATE[@CLIPS@] = {@RATE@};
static const float BV_DURATION[@CLIPS@] = {@DURATION@};
static const float BV_PERIOD[@CLIPS@] = {@PERIOD@};

float4 bv_fetch(BV_TEXTURE_IN int row, int bone, int k)
{
    @ADDRESS@
#if !BV_ROW_ORIGIN_TOP
    y = BV_TEXTURE_ROWS - 1 - y;  // an EXR scanline → the engine's bottom-up row
#endif
    return bv_bones.Load(int3(x, y, 0));
}

// Clip-local time t (seconds) → texture rows of the two frames around it and the blend fraction.
void bv_frame(int clip, float t, bool do_loop, out int row_a, out int row_b, out float u)
{
    int first = BV_FIRST_ROW[clip];
    int last = BV_FRAMES[clip] - 1;
    float period = BV_PERIOD[clip];
    row_a = first;
    row_b = first;
    u = 0.0;
    if (last < 1 || period <= 0.0)
        return;
    float local = do_loop ? t - period * floor(t / period) : clamp(t, 0.0, BV_DURATION[clip]);
    // held at the end: the last frame itself, not duration × rate rounded a hair below it
    float f = (do_loop || t < BV_DURATION[clip]) ? local * BV_RATE[clip] : (float)last;
    int a = min((int)floor(f), last);
    u = min(f - (float)a, 1.0);
    int b = a < last ? a + 1 : (do_loop ? 0 : last);
    row_a = first + a;
    row_b = first + b;
}

// Per-instance playback: the clip's local time from the scene time, computed on the GPU.
float bv_clip_time(float time, float start, float speed)
{
    return (time - start) * speed;
}

void bv_influences(float4 color, float2 uv1, float2 uv2, out int4 bones, out float4 weights)
{
    weights = float4(color.rgb, 1.0 - (color.r + color.g + color.b));
#if BV_UV_FLIP_V
    uv1.y = 1.0 - uv1.y;
    uv2.y = 1.0 - uv2.y;
#endif
//#if compact7
    int x = (int)(uv1.x + 0.5);
    int y = (int)(uv1.y + 0.5);
    bones = int4((int)(color.a * 255.0 + 0.5), x & 127, y & 127, ((x >> 7) << 4) | (y >> 7));
//#endif
//#if wide11
    bones = int4((int)(uv1.x + 0.5), (int)(uv1.y + 0.5), (int)(uv2.x + 0.5), (int)(uv2.y + 0.5));
//#endif
}

float3 bv_rotate(float4 q, float3 v)
{
    float3 t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

float4 bv_texel(BV_TEXTURE_IN int row_a, int row_b, float u, int bone, int k)
{
#if BV_INTERPOLATE
    return lerp(bv_fetch(BV_TEXTURE row_a, bone, k), bv_fetch(BV_TEXTURE row_b, bone, k), u);
#else
    return bv_fetch(BV_TEXTURE row_a, bone, k);
#endif
}

// Skin one vertex at clip-local time t. Normal and tangent (xyz) are rotated, not translated.
void bv_skin(BV_TEXTURE_IN float3 position, float3 normal, float3 tangent, float4 color, float2 uv1, float2 uv2,
             int clip, float t, bool do_loop,
             out float3 out_position, out float3 out_normal, out float3 out_tangent)
{
    int4 bones;
    float4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
#if BV_INFLUENCES < 4
    float kept = weights[0];  // influence LOD: renormalise the strongest BV_INFLUENCES
    [unroll] for (int j = 1; j < BV_INFLUENCES; ++j)
        kept += weights[j];
    weights /= kept;
#endif
    int row_a, row_b;
    float u;
    bv_frame(clip, t, do_loop, row_a, row_b, u);
    float3 p = 0.0, n = 0.0, tg = 0.0;
//#if lbs
    [unroll] for (int i = 0; i < BV_INFLUENCES; ++i)
    {
        int bone = bones[i];
        float w = weights[i];
        float4 motion = bv_texel(BV_TEXTURE row_a, row_b, u, bone, 0);  // D(pivot) - pivot, uniform scale
        float4 q = bv_texel(BV_TEXTURE row_a, row_b, u, bone, 1);
        q *= rsqrt(dot(q, q));
        float3 pivot = bv_fetch(BV_TEXTURE BV_PIVOT_ROW, bone, 0).xyz;
        p += w * (motion.w * bv_rotate(q, position - pivot) + pivot + motion.xyz);
        n += w * bv_rotate(q, normal);
        tg += w * bv_rotate(q, tangent);
    }
//#endif
//#if matrix
    [unroll] for (int i = 0; i < BV_INFLUENCES; ++i)
    {
        int bone = bones[i];
        float w = weights[i];
        float4 r0 = bv_texel(BV_TEXTURE row_a, row_b, u, bone, 0);
        float4 r1 = bv_texel(BV_TEXTURE row_a, row_b, u, bone, 1);
        float4 r2 = bv_texel(BV_TEXTURE row_a, row_b, u, bone, 2);
        float3 pivot = bv_fetch(BV_TEXTURE BV_PIVOT_ROW, bone, 0).xyz;
        float3 l = position - pivot;
        p += w * (float3(dot(r0.xyz, l), dot(r1.xyz, l), dot(r2.xyz, l)) + pivot + float3(r0.w, r1.w, r2.w));
        n += w * float3(dot(r0.xyz, normal), dot(r1.xyz, normal), dot(r2.xyz, normal));
        tg += w * float3(dot(r0.xyz, tangent), dot(r1.xyz, tangent), dot(r2.xyz, tangent));
    }
//#endif
//#if dqs
    float4 real0 = bv_texel(BV_TEXTURE row_a, row_b, u, bones[0], 0);
    float4 br = weights[0] * real0;
    float4 bd = weights[0] * bv_texel(BV_TEXTURE row_a, row_b, u, bones[0], 1);
    [unroll] for (int i = 1; i < BV_INFLUENCES; ++i)
    {
        float4 real = bv_texel(BV_TEXTURE row_a, row_b, u, bones[i], 0);
        float4 dual = bv_texel(BV_TEXTURE row_a, row_b, u, bones[i], 1);
        float w = dot(real, real0) < 0.0 ? -weights[i] : weights[i];  // antipodality fix vs the first
        br += w * real;
        bd += w * dual;
    }
    float inv = rsqrt(dot(br, br));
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
float4 bv_pose_mix(BV_TEXTURE_IN int a0, int a1, float ua, int b0, int b1, float ub, float w, int bone, int k)
{
    return lerp(bv_texel(BV_TEXTURE a0, a1, ua, bone, k), bv_texel(BV_TEXTURE b0, b1, ub, bone, k), w);
}

void bv_skin_blend(BV_TEXTURE_IN float3 position, float3 normal, float3 tangent, float4 color, float2 uv1,
                   float2 uv2, int clip_a, float t_a, int clip_b, float t_b, float w, bool do_loop,
                   out float3 out_position, out float3 out_normal, out float3 out_tangent)
{
    int4 bones;
    float4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
    int a0, a1, b0, b1;
    float ua, ub;
    bv_frame(clip_a, t_a, do_loop, a0, a1, ua);
    bv_frame(clip_b, t_b, do_loop, b0, b1, ub);
    float3 p = 0.0, n = 0.0, tg = 0.0;
//#if lbs
    [unroll] for (int i = 0; i < 4; ++i)
    {
        int bone = bones[i];
        float wi = weights[i];
        float4 motion = bv_pose_mix(BV_TEXTURE a0, a1, ua, b0, b1, ub, w, bone, 0);  // D(pivot) - pivot, scale
        float4 qa = bv_texel(BV_TEXTURE a0, a1, ua, bone, 1);
        float4 qb = bv_texel(BV_TEXTURE b0, b1, ub, bone, 1);
        if (dot(qa, qb) < 0.0)
            qb = -qb;  // the short arc
        float4 q = lerp(qa, qb, w);
        q *= rsqrt(dot(q, q));
        float3 pivot = bv_fetch(BV_TEXTURE BV_PIVOT_ROW, bone, 0).xyz;
        p += wi * (motion.w * bv_rotate(q, position - pivot) + pivot + motion.xyz);
        n += wi * bv_rotate(q, normal);
        tg += wi * bv_rotate(q, tangent);
    }
//#endif
//#if matrix
    [unroll] for (int i = 0; i < 4; ++i)
    {
        int bone = bones[i];
        float wi = weights[i];
        float4 r0 = bv_pose_mix(BV_TEXTURE a0, a1, ua, b0, b1, ub, w, bone, 0);
        float4 r1 = bv_pose_mix(BV_TEXTURE a0, a1, ua, b0, b1, ub, w, bone, 1);
        float4 r2 = bv_pose_mix(BV_TEXTURE a0, a1, ua, b0, b1, ub, w, bone, 2);
        float3 pivot = bv_fetch(BV_TEXTURE BV_PIVOT_ROW, bone, 0).xyz;
        float3 l = position - pivot;
        p += wi * (float3(dot(r0.xyz, l), dot(r1.xyz, l), dot(r2.xyz, l)) + pivot + float3(r0.w, r1.w, r2.w));
        n += wi * float3(dot(r0.xyz, normal), dot(r1.xyz, normal), dot(r2.xyz, normal));
        tg += wi * float3(dot(r0.xyz, tangent), dot(r1.xyz, tangent), dot(r2.xyz, tangent));
    }
//#endif
//#if dqs
    float4 br = 0.0, bd = 0.0, real0 = 0.0;
    [unroll] for (int i = 0; i < 4; ++i)
    {
        int bone = bones[i];
        float4 ra = bv_texel(BV_TEXTURE a0, a1, ua, bone, 0);
        float4 rb = bv_texel(BV_TEXTURE b0, b1, ub, bone, 0);
        float4 db = bv_texel(BV_TEXTURE b0, b1, ub, bone, 1);
        if (dot(ra, rb) < 0.0)  // the short arc: B sign-aligned to A
        {
            rb = -rb;
            db = -db;
        }
        float4 real = lerp(ra, rb, w);
        float4 dual = lerp(bv_texel(BV_TEXTURE a0, a1, ua, bone, 1), db, w);
        if (i == 0)
            real0 = real;
        float wi = dot(real, real0) < 0.0 ? -weights[i] : weights[i];  // antipodality fix vs the first
        br += wi * real;
        bd += wi * dual;
    }
    float inv = rsqrt(dot(br, br));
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
static const int BV_ROOT_SLOT = @ROOT_SLOT@;
static const float BV_ROOT_DX[@CLIPS@] = {@ROOT_DX@};
static const float BV_ROOT_DZ[@CLIPS@] = {@ROOT_DZ@};
static const float BV_ROOT_DYAW[@CLIPS@] = {@ROOT_DYAW@};

// Root motion of a clip at clip-local time t within the current loop: (x, z, yaw). Apply it as
// p' = Ry(yaw) p + (x, 0, z) in model space (yaw in radians about +Y). Looping, a loop ends at the
// clip's displacement per loop: compose floor(t / period) of those before it (docs/shaders.md).
float3 bv_root_motion(BV_TEXTURE_IN int clip, float t, bool do_loop)
{
    int row_a, row_b;
    float u;
    bv_frame(clip, t, do_loop, row_a, row_b, u);
    float span = BV_RATE[clip] * BV_PERIOD[clip];
#if BV_INTERPOLATE
    float f = (float)(row_a - BV_FIRST_ROW[clip]) + u;
#else
    float f = (float)(row_a - BV_FIRST_ROW[clip]);
#endif
    float phase = (BV_FRAMES[clip] > 1 && span > 0.0) ? f / span : 0.0;
    float3 e = bv_texel(BV_TEXTURE row_a, row_b, u, BV_ROOT_SLOT, 0).xyz;
    return e + phase * float3(BV_ROOT_DX[clip], BV_ROOT_DZ[clip], BV_ROOT_DYAW[clip]);
}
//#endif

// --- motionvectors ---
// Motion vectors (TAA, TSR, motion blur): the vertex skinned at t and at the previous frame's time
// t - dt, in one call. The influences and the pivots are read once; when both times fall in the
// same frame interval (the same rows: dt uniform, so every vertex takes the same branch) one pair
// of fetches serves both times with their two blend fractions, else the previous rows are fetched.

// One texel of a bone at both times: rows (row_a, row_b) at u now, (prev_a, prev_b) at prev_u before.
void bv_texel_motion(BV_TEXTURE_IN int row_a, int row_b, float u, int prev_a, int prev_b, float prev_u,
                     int bone, int k, out float4 now, out float4 prev)
{
    float4 a = bv_fetch(BV_TEXTURE row_a, bone, k);
    float4 pa = a;
    if (prev_a != row_a)
        pa = bv_fetch(BV_TEXTURE prev_a, bone, k);
#if BV_INTERPOLATE
    float4 b = bv_fetch(BV_TEXTURE row_b, bone, k);
    float4 pb = b;
    if (prev_a != row_a)
        pb = bv_fetch(BV_TEXTURE prev_b, bone, k);
    now = lerp(a, b, u);
    prev = lerp(pa, pb, prev_u);
#else
    now = a;
    prev = pa;
#endif
}

// The per-influence point of each mode, as bv_skin computes it.
//#if lbs
float3 bv_lbs_point(float4 motion, float4 q, float3 pivot, float3 position)
{
    return motion.w * bv_rotate(q, position - pivot) + pivot + motion.xyz;
}
//#endif
//#if matrix
float3 bv_matrix_point(float4 r0, float4 r1, float4 r2, float3 pivot, float3 position)
{
    float3 l = position - pivot;
    return float3(dot(r0.xyz, l), dot(r1.xyz, l), dot(r2.xyz, l)) + pivot + float3(r0.w, r1.w, r2.w);
}
//#endif
//#if dqs
float3 bv_dqs_point(float4 br, float4 bd, float3 position)
{
    return bv_rotate(br, position) + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
}
//#endif

// bv_skin at clip-local time t, plus the position at t - dt (the previous frame's clip time).
void bv_skin_motion(BV_TEXTURE_IN float3 position, float3 normal, float3 tangent, float4 color, float2 uv1,
                    float2 uv2, int clip, float t, float dt, bool do_loop,
                    out float3 out_position, out float3 out_previous_position, out float3 out_normal,
                    out float3 out_tangent)
{
    int4 bones;
    float4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
#if BV_INFLUENCES < 4
    float kept = weights[0];  // influence LOD, as bv_skin
    [unroll] for (int j = 1; j < BV_INFLUENCES; ++j)
        kept += weights[j];
    weights /= kept;
#endif
    int row_a, row_b, prev_a, prev_b;
    float u, prev_u;
    bv_frame(clip, t, do_loop, row_a, row_b, u);
    bv_frame(clip, t - dt, do_loop, prev_a, prev_b, prev_u);
    float3 p = 0.0, pp = 0.0, n = 0.0, tg = 0.0;
//#if lbs
    [unroll] for (int i = 0; i < BV_INFLUENCES; ++i)
    {
        int bone = bones[i];
        float w = weights[i];
        float4 motion, prev_motion, q, prev_q;
        bv_texel_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bone, 0, motion, prev_motion);
        bv_texel_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bone, 1, q, prev_q);
        q *= rsqrt(dot(q, q));
        prev_q *= rsqrt(dot(prev_q, prev_q));
        float3 pivot = bv_fetch(BV_TEXTURE BV_PIVOT_ROW, bone, 0).xyz;
        p += w * bv_lbs_point(motion, q, pivot, position);
        pp += w * bv_lbs_point(prev_motion, prev_q, pivot, position);
        n += w * bv_rotate(q, normal);
        tg += w * bv_rotate(q, tangent);
    }
//#endif
//#if matrix
    [unroll] for (int i = 0; i < BV_INFLUENCES; ++i)
    {
        int bone = bones[i];
        float w = weights[i];
        float4 r0, r1, r2, s0, s1, s2;
        bv_texel_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bone, 0, r0, s0);
        bv_texel_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bone, 1, r1, s1);
        bv_texel_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bone, 2, r2, s2);
        float3 pivot = bv_fetch(BV_TEXTURE BV_PIVOT_ROW, bone, 0).xyz;
        p += w * bv_matrix_point(r0, r1, r2, pivot, position);
        pp += w * bv_matrix_point(s0, s1, s2, pivot, position);
        n += w * float3(dot(r0.xyz, normal), dot(r1.xyz, normal), dot(r2.xyz, normal));
        tg += w * float3(dot(r0.xyz, tangent), dot(r1.xyz, tangent), dot(r2.xyz, tangent));
    }
//#endif
//#if dqs
    float4 real0, prev_real0, dual0, prev_dual0;
    bv_texel_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones[0], 0, real0, prev_real0);
    bv_texel_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones[0], 1, dual0, prev_dual0);
    float4 br = weights[0] * real0, bd = weights[0] * dual0;
    float4 pbr = weights[0] * prev_real0, pbd = weights[0] * prev_dual0;
    [unroll] for (int i = 1; i < BV_INFLUENCES; ++i)
    {
        float4 real, prev_real, dual, prev_dual;
        bv_texel_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones[i], 0, real, prev_real);
        bv_texel_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones[i], 1, dual, prev_dual);
        float w = dot(real, real0) < 0.0 ? -weights[i] : weights[i];  // antipodality fix vs the first
        float pw = dot(prev_real, prev_real0) < 0.0 ? -weights[i] : weights[i];
        br += w * real;
        bd += w * dual;
        pbr += pw * prev_real;
        pbd += pw * prev_dual;
    }
    float inv = rsqrt(dot(br, br));
    br *= inv;
    bd *= inv;
    float pinv = rsqrt(dot(pbr, pbr));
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
