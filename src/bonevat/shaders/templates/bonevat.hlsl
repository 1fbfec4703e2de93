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

//#if joint-pass
// The pose pass's bindings (bv_pose_pass, at the end of this file).
Texture2D<float4> bv_bones : register(t1);
StructuredBuffer<float4> bv_skeleton : register(t2);
StructuredBuffer<float4> bv_fades : register(t3);
RWStructuredBuffer<float4> bv_pose_out : register(u4);
//#endif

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

// Per clip: (first row, last frame, rate, span: frames per loop, period × rate), the tables above in
// one; a clip of one frame, or with no period to loop over, has rate 0 and span 1 here, so that it
// holds its first frame.
static const float4 BV_CLIP[@CLIPS@] = {@CLIP_TABLE@};
//#if sections

// Frames in sections (bonevat.json clips[].sections, docs/frame-rates.md): from key interval K on,
// frame F is on key K and each key interval holds m frames, so the frame at key-interval time x is
// (F − K·m) + x·m. Per clip @SECTION_ROWS@ rows (F − K·m, m), and the first keys K of its sections
// after the first in BV_SECTION_KEY (1e30 for unused rows): the row is the count of those at or
// before x. A clip of even frames has one row, (0, 1), and counts frames as its key intervals.
@SECTION_KEY_DECL@
static const float2 BV_SECTION[@SECTION_ROWS@ * @CLIPS@] = {@SECTIONS@};

// Key-interval time x (≥ 0) → frame number: the last of the clip's sections starting at or before x.
float bv_section_frame(int clip, float x)
{
    @SECTION_ROW@
    float2 s = BV_SECTION[@SECTION_ROWS@ * clip + (int)(n)];
    return s.x + x * s.y;
}
//#endif

// Texel k of a bone in a row: the slot's first texel's address, then k to the right (a slot's
// texels never straddle two lines).
float4 bv_fetch(BV_TEXTURE_IN uint row, uint bone, int k)
{
    @ADDRESS@
#if !BV_ROW_ORIGIN_TOP
    y = BV_TEXTURE_ROWS - 1 - y;  // an EXR scanline → the engine's bottom-up row
#endif
    return bv_bones[uint2(x, y) + uint2(k, 0)];
}
//#if pivot

// Each bone's pivot p (xyz; w = 0), as the texture's pivot row holds it: constants of the shader,
// so that skinning fetches no texel for them. Define BV_PIVOT_FETCH 1 to read the pivot row instead.
#ifndef BV_PIVOT_FETCH
#define BV_PIVOT_FETCH 0
#endif
static const int BV_SLOTS = @SLOTS@;
static const float4 BV_PIVOT[@SLOTS@] = {@PIVOTS@};

// The pivots of the four influences' bones: row i is influence i's (0 past BV_INFLUENCES).
float4x4 bv_pivots(BV_TEXTURE_IN uint4 bones)
{
    float4x4 p = 0.0;
#if BV_PIVOT_FETCH
    [unroll] for (int i = 0; i < BV_INFLUENCES; ++i)
        p[i] = float4(bv_fetch(BV_TEXTURE BV_PIVOT_ROW, bones[i], 0).xyz, 0.0);
#else
    float4 pivots[BV_SLOTS] = BV_PIVOT;  // one copy of the table, indexed four times
    [unroll] for (int i = 0; i < BV_INFLUENCES; ++i)
        p[i] = pivots[bones[i]];
#endif
    return p;
}
//#endif

// Clip-local time t (seconds) → texture rows of the two frames around it and the blend fraction.
// Frame numbers are exact in float (< 2^24).
void bv_frame(int clip, float t, bool do_loop, out uint row_a, out uint row_b, out float u)
{
    float4 c = BV_CLIP[clip];
    // the frame number: mod(t, period) × rate, as mod(t × rate, span)
    float f = fmod(t * c.z, c.w);  // x - c.w trunc(x / c.w), exact; + c.w below 0: x mod c.w
    f = do_loop ? (f < 0.0 ? f + c.w : f) : clamp(t, 0.0, BV_DURATION[clip]) * c.z;
//#if sections
    f = bv_section_frame(clip, f);  // c.z counted key intervals
//#endif
    // held at the end: the last frame itself, not duration × rate rounded a hair below it
    f = (do_loop || t < BV_DURATION[clip]) ? f : c.y;
    float a = min(floor(f), c.y);
    u = min(f - a, 1.0);
    float row = c.x + a;
    row_a = (uint)row;
    row_b = (uint)(a < c.y ? row + 1.0 : (do_loop ? c.x : row));  // the next frame, or the first / last
}

// Per-instance playback: the clip's local time from the scene time, computed on the GPU.
float bv_clip_time(float time, float start, float speed)
{
    return (time - start) * speed;
}

void bv_influences(float4 color, float2 uv1, float2 uv2, out uint4 bones, out float4 weights)
{
    weights = color;
    weights.w = 1.0 - dot(color, float4(1.0, 1.0, 1.0, 0.0));
#if BV_UV_FLIP_V
    uv1.y = 1.0 - uv1.y;
    uv2.y = 1.0 - uv2.y;
#endif
//#if compact7
    uint2 xy = (uint2)(uv1 + 0.5);
    uint2 high = xy >> 7;
    uint a = (uint)(color.a * 255.0 + 0.5);
    bones = uint4(a & 127, xy & 127, ((high.x << 4) | high.y) & 127);
    // w0's two low bits e = b + 2c (b: bit 7 of the alpha byte, c: bit 10 of uv1.x, both unused
    // by the indices) move e / 1020 from w1 to w0
    weights += dot(step(float2(127.5 / 255.0, 1023.5), float2(color.a, uv1.x)),
                   float2(1.0 / 1020.0, 2.0 / 1020.0)) * float4(1.0, -1.0, 0.0, 0.0);
//#endif
//#if wide11
    bones = uint4((uint)(uv1.x + 0.5), (uint)(uv1.y + 0.5), (uint)(uv2.x + 0.5), (uint)(uv2.y + 0.5));
//#endif
#if BV_INFLUENCES < 4
    float kept = weights[0];  // influence LOD: renormalise the strongest BV_INFLUENCES
    [unroll] for (int j = 1; j < BV_INFLUENCES; ++j)
        kept += weights[j];
    weights /= kept;
    [unroll] for (int z = BV_INFLUENCES; z < 4; ++z)
        weights[z] = 0.0;
#endif
}

float3 bv_rotate(float4 q, float3 v)
{
    float3 t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

float4 bv_texel(BV_TEXTURE_IN uint row_a, uint row_b, float u, uint bone, int k)
{
#if BV_INTERPOLATE
    return lerp(bv_fetch(BV_TEXTURE row_a, bone, k), bv_fetch(BV_TEXTURE row_b, bone, k), u);
#else
    return bv_fetch(BV_TEXTURE row_a, bone, k);
#endif
}

// Texel k of the four influences' bones, blended between the two frames: row i is influence i's
// (`none` past BV_INFLUENCES, where the weight is 0).
float4x4 bv_texels(BV_TEXTURE_IN uint row_a, uint row_b, float u, uint4 bones, int k, float4 none)
{
    float4x4 m = float4x4(none, none, none, none);
    [unroll] for (int i = 0; i < BV_INFLUENCES; ++i)
        m[i] = bv_texel(BV_TEXTURE row_a, row_b, u, bones[i], k);
    return m;
}

// The four influences are skinned together: row i of each float4x4 below is influence i's texel,
// and a sum over the influences weighted by a float4 w is one product, mul(w, m).
//#if lbs
// Linear blend skinning, as bonevat.decode.skin_lbs. Bone i moves a point x to
// s R (x - p) + p + m (m: motion D(p) - p, s: uniform scale; q4, m4 and p4 hold q, (m, s), (p, 0)),
// and its rotation, from the quaternion q = (v, q.w) as blended (not normalised), is
//   R l = l + k (q.w t + v × t),  t = v × l,  k = 2 / |q|²,
// so that, with Σ w = 1, the point is x + Σ (g - w) l + Σ g k (q.w t + v × t) + Σ w m (g = w s,
// l = x - p): weighted sums over the influences of per-influence vectors, one product each.
float4 bv_lbs_k(float4x4 q4)
{
    return 2.0 / float4(dot(q4[0], q4[0]), dot(q4[1], q4[1]), dot(q4[2], q4[2]), dot(q4[3], q4[3]));
}

// Σ_i w_i (s_i R_i (x - p_i) + p_i + m_i), as above.
float3 bv_lbs_point(float4x4 q4, float4x4 m4, float4x4 p4, float4 k, float4 w, float3 x)
{
    float4x3 v = (float4x3)q4;  // rows v_i
    float4x3 l = float4x3(x - p4[0].xyz, x - p4[1].xyz, x - p4[2].xyz, x - p4[3].xyz);
    float4x3 t = float4x3(cross(v[0], l[0]), cross(v[1], l[1]), cross(v[2], l[2]), cross(v[3], l[3]));
    float4x3 vt = float4x3(cross(v[0], t[0]), cross(v[1], t[1]), cross(v[2], t[2]), cross(v[3], t[3]));
    float4 g = w * mul(m4, float4(0.0, 0.0, 0.0, 1.0));  // w_i s_i
    float4 gk = g * k;
    float4 b = gk * mul(q4, float4(0.0, 0.0, 0.0, 1.0));  // g_i k_i q_i.w
    return x + mul(g - w, l) + mul(b, t) + mul(gk, vt) + mul(w, m4).xyz;
}

// Σ_i w_i R_i d for a direction d: R d = c d + k q.w (v × d) + k v (v · d), c = k q.w² - 1, so
// Σ w R d = c d + a × d + Σ w k v (v · d) with c = Σ w c_i and a = Σ w k q.w v.
float3 bv_lbs_direction(float4x3 v, float4 wk, float c, float3 a, float3 d)
{
    return c * d + cross(a, d) + mul(wk * mul(v, d), v);
}

void bv_lbs(float4x4 q4, float4x4 m4, float4x4 p4, float4 w, float3 position, float3 normal, float3 tangent,
            out float3 out_position, out float3 out_normal, out float3 out_tangent)
{
#if BV_INFLUENCES == 1
    float4 q = q4[0] * rsqrt(dot(q4[0], q4[0]));  // one influence, weight 1: its bone alone
    out_position = m4[0].w * bv_rotate(q, position - p4[0].xyz) + p4[0].xyz + m4[0].xyz;
    out_normal = normalize(bv_rotate(q, normal));
    out_tangent = normalize(bv_rotate(q, tangent));
#else
    float4 k = bv_lbs_k(q4);
    float4 qw = mul(q4, float4(0.0, 0.0, 0.0, 1.0));  // q_i.w
    float4x3 v = (float4x3)q4;
    float4 wk = w * k;
    float4 b = wk * qw;
    float c = dot(b, qw) - 1.0;  // Σ w (k q.w² - 1), Σ w = 1
    float3 a = mul(b, v);
    out_position = bv_lbs_point(q4, m4, p4, k, w, position);
    out_normal = normalize(bv_lbs_direction(v, wk, c, a, normal));
    out_tangent = normalize(bv_lbs_direction(v, wk, c, a, tangent));
#endif
}
//#endif
//#if matrix
// Bone i moves x to A (x - p) + p + t, [A | t] its stored rows (r0, r1, r2: row 0, 1, 2 of each
// influence, in the influence's row). The rows blended over the influences skin the directions, and
// x - p_i is split into x, shared, and p_i, per influence.
float3 bv_matrix_point(float4x4 r0, float4x4 r1, float4x4 r2, float4x4 p4, float4 w, float3 x)
{
    float4x4 blend = float4x4(mul(w, r0), mul(w, r1), mul(w, r2), float4(0.0, 0.0, 0.0, 0.0));
    float4x4 ap = 0.0;  // row i: A_i p_i - p_i
    [unroll] for (int i = 0; i < BV_INFLUENCES; ++i)
        ap[i] = mul(float4x4(r0[i], r1[i], r2[i], float4(0.0, 0.0, 0.0, 0.0)), p4[i]) - p4[i];
    return (mul(blend, float4(x, 1.0)) - mul(w, ap)).xyz;
}

void bv_matrix(float4x4 r0, float4x4 r1, float4x4 r2, float4x4 p4, float4 w, float3 position, float3 normal,
               float3 tangent, out float3 out_position, out float3 out_normal, out float3 out_tangent)
{
    float4x4 blend = float4x4(mul(w, r0), mul(w, r1), mul(w, r2), float4(0.0, 0.0, 0.0, 0.0));
    out_position = bv_matrix_point(r0, r1, r2, p4, w, position);
    out_normal = normalize(mul(blend, normal.xyzz * float4(1.0, 1.0, 1.0, 0.0)).xyz);
    out_tangent = normalize(mul(blend, tangent.xyzz * float4(1.0, 1.0, 1.0, 0.0)).xyz);
}
//#endif
//#if dqs
// Dual quaternion skinning: the real (r4) and dual (d4) parts blended with the weights, each
// influence's sign flipped where its real part is antipodal to the first's; normalised by the real
// norm. Returns the blended (real, dual).
void bv_dqs_blend(float4x4 r4, float4x4 d4, float4 w, out float4 br, out float4 bd)
{
    float4 sw = mul(r4, r4[0]) < 0.0 ? -w : w;  // antipodality fix vs the first
    br = mul(sw, r4);
    bd = mul(sw, d4);
    float inv = rsqrt(dot(br, br));
    br *= inv;
    bd *= inv;
}

float3 bv_dqs_point(float4 br, float4 bd, float3 position)
{
    return bv_rotate(br, position) + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
}
//#endif

// Skin one vertex at clip-local time t. Normal and tangent (xyz) are rotated, not translated.
void bv_skin(BV_TEXTURE_IN float3 position, float3 normal, float3 tangent, float4 color, float2 uv1, float2 uv2,
             int clip, float t, bool do_loop,
             out float3 out_position, out float3 out_normal, out float3 out_tangent)
{
    uint4 bones;
    float4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
    uint row_a, row_b;
    float u;
    bv_frame(clip, t, do_loop, row_a, row_b, u);
//#if lbs
    float4x4 m4 = bv_texels(BV_TEXTURE row_a, row_b, u, bones, 0, 0.0);  // D(pivot) - pivot, uniform scale
    float4x4 q4 = bv_texels(BV_TEXTURE row_a, row_b, u, bones, 1, float4(0.0, 0.0, 0.0, 1.0));
    bv_lbs(q4, m4, bv_pivots(BV_TEXTURE bones), weights, position, normal, tangent, out_position, out_normal,
           out_tangent);
//#endif
//#if matrix
    float4x4 r0 = bv_texels(BV_TEXTURE row_a, row_b, u, bones, 0, 0.0);
    float4x4 r1 = bv_texels(BV_TEXTURE row_a, row_b, u, bones, 1, 0.0);
    float4x4 r2 = bv_texels(BV_TEXTURE row_a, row_b, u, bones, 2, 0.0);
    bv_matrix(r0, r1, r2, bv_pivots(BV_TEXTURE bones), weights, position, normal, tangent, out_position,
              out_normal, out_tangent);
//#endif
//#if dqs
    float4 br, bd;
    bv_dqs_blend(bv_texels(BV_TEXTURE row_a, row_b, u, bones, 0, float4(0.0, 0.0, 0.0, 1.0)),
                 bv_texels(BV_TEXTURE row_a, row_b, u, bones, 1, 0.0), weights, br, bd);
    out_position = bv_dqs_point(br, bd, position);
    out_normal = normalize(bv_rotate(br, normal));
    out_tangent = normalize(bv_rotate(br, tangent));
//#endif
}

// --- crossfade ---
// Cross-fade between two clips: pose A (clip_a at t_a) and pose B (clip_b at t_b) are blended per
// bone with weight w (0: A, 1: B) before skinning, as bonevat.decode.pose_blend does.
// lbs: nlerp of the quaternions, B's sign-aligned to A's (the short arc), lerp of motion and scale.
// dqs: B's dual quaternion sign-aligned by its real part, then both parts lerp.
// matrix: the 3x4 rows lerp; the blended matrix is not rigid (see docs/shaders.md, "Cross-fades").
float4x4 bv_pose_mix(float4x4 a, float4x4 b, float w)
{
    return float4x4(lerp(a[0], b[0], w), lerp(a[1], b[1], w), lerp(a[2], b[2], w), lerp(a[3], b[3], w));
}

// B's rows negated where their dot product with A's (of `sa`, `sb`) is negative: the short arc.
float4x4 bv_short_arc(float4x4 sa, float4x4 sb, float4x4 b)
{
    float4 d = float4(dot(sa[0], sb[0]), dot(sa[1], sb[1]), dot(sa[2], sb[2]), dot(sa[3], sb[3]));
    float4 s = d < 0.0 ? -1.0 : 1.0;
    return float4x4(s.x * b[0], s.y * b[1], s.z * b[2], s.w * b[3]);
}

void bv_skin_blend(BV_TEXTURE_IN float3 position, float3 normal, float3 tangent, float4 color, float2 uv1,
                   float2 uv2, int clip_a, float t_a, int clip_b, float t_b, float w, bool do_loop,
                   out float3 out_position, out float3 out_normal, out float3 out_tangent)
{
    uint4 bones;
    float4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
    uint a0, a1, b0, b1;
    float ua, ub;
    bv_frame(clip_a, t_a, do_loop, a0, a1, ua);
    bv_frame(clip_b, t_b, do_loop, b0, b1, ub);
//#if lbs
    float4x4 m4 = bv_pose_mix(bv_texels(BV_TEXTURE a0, a1, ua, bones, 0, 0.0),
                              bv_texels(BV_TEXTURE b0, b1, ub, bones, 0, 0.0), w);  // D(pivot) - pivot, scale
    float4x4 qa = bv_texels(BV_TEXTURE a0, a1, ua, bones, 1, float4(0.0, 0.0, 0.0, 1.0));
    float4x4 qb = bv_texels(BV_TEXTURE b0, b1, ub, bones, 1, float4(0.0, 0.0, 0.0, 1.0));
    float4x4 q4 = bv_pose_mix(qa, bv_short_arc(qa, qb, qb), w);
    bv_lbs(q4, m4, bv_pivots(BV_TEXTURE bones), weights, position, normal, tangent, out_position, out_normal,
           out_tangent);
//#endif
//#if matrix
    float4x4 r0 = bv_pose_mix(bv_texels(BV_TEXTURE a0, a1, ua, bones, 0, 0.0),
                              bv_texels(BV_TEXTURE b0, b1, ub, bones, 0, 0.0), w);
    float4x4 r1 = bv_pose_mix(bv_texels(BV_TEXTURE a0, a1, ua, bones, 1, 0.0),
                              bv_texels(BV_TEXTURE b0, b1, ub, bones, 1, 0.0), w);
    float4x4 r2 = bv_pose_mix(bv_texels(BV_TEXTURE a0, a1, ua, bones, 2, 0.0),
                              bv_texels(BV_TEXTURE b0, b1, ub, bones, 2, 0.0), w);
    bv_matrix(r0, r1, r2, bv_pivots(BV_TEXTURE bones), weights, position, normal, tangent, out_position,
              out_normal, out_tangent);
//#endif
//#if dqs
    float4x4 ra = bv_texels(BV_TEXTURE a0, a1, ua, bones, 0, float4(0.0, 0.0, 0.0, 1.0));
    float4x4 rb = bv_texels(BV_TEXTURE b0, b1, ub, bones, 0, float4(0.0, 0.0, 0.0, 1.0));
    float4x4 da = bv_texels(BV_TEXTURE a0, a1, ua, bones, 1, 0.0);
    float4x4 db = bv_texels(BV_TEXTURE b0, b1, ub, bones, 1, 0.0);
    float4 br, bd;
    bv_dqs_blend(bv_pose_mix(ra, bv_short_arc(ra, rb, rb), w), bv_pose_mix(da, bv_short_arc(ra, rb, db), w),
                 weights, br, bd);
    out_position = bv_dqs_point(br, bd, position);
    out_normal = normalize(bv_rotate(br, normal));
    out_tangent = normalize(bv_rotate(br, tangent));
//#endif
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
    uint row_a, row_b;
    float u;
    bv_frame(clip, t, do_loop, row_a, row_b, u);
    float span = BV_RATE[clip] * BV_PERIOD[clip];
#if BV_INTERPOLATE
    float f = (float)((int)row_a - BV_FIRST_ROW[clip]) + u;
#else
    float f = (float)((int)row_a - BV_FIRST_ROW[clip]);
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
void bv_texel_motion(BV_TEXTURE_IN uint row_a, uint row_b, float u, uint prev_a, uint prev_b, float prev_u,
                     uint bone, int k, out float4 now, out float4 prev)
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

// bv_texels at both times.
void bv_texels_motion(BV_TEXTURE_IN uint row_a, uint row_b, float u, uint prev_a, uint prev_b, float prev_u,
                      uint4 bones, int k, float4 none, out float4x4 now, out float4x4 prev)
{
    now = float4x4(none, none, none, none);
    prev = now;
    [unroll] for (int i = 0; i < BV_INFLUENCES; ++i)
    {
        float4 a, b;
        bv_texel_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones[i], k, a, b);
        now[i] = a;
        prev[i] = b;
    }
}

// bv_skin at clip-local time t, plus the position at t - dt (the previous frame's clip time).
void bv_skin_motion(BV_TEXTURE_IN float3 position, float3 normal, float3 tangent, float4 color, float2 uv1,
                    float2 uv2, int clip, float t, float dt, bool do_loop,
                    out float3 out_position, out float3 out_previous_position, out float3 out_normal,
                    out float3 out_tangent)
{
    uint4 bones;
    float4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
    uint row_a, row_b, prev_a, prev_b;
    float u, prev_u;
    bv_frame(clip, t, do_loop, row_a, row_b, u);
    bv_frame(clip, t - dt, do_loop, prev_a, prev_b, prev_u);
//#if lbs
    float4x4 m4, pm4, q4, pq4;
    bv_texels_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones, 0, 0.0, m4, pm4);
    bv_texels_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones, 1, float4(0.0, 0.0, 0.0, 1.0),
                     q4, pq4);
    float4x4 p4 = bv_pivots(BV_TEXTURE bones);
    bv_lbs(q4, m4, p4, weights, position, normal, tangent, out_position, out_normal, out_tangent);
    out_previous_position = bv_lbs_point(pq4, pm4, p4, bv_lbs_k(pq4), weights, position);
//#endif
//#if matrix
    float4x4 r0, r1, r2, s0, s1, s2;
    bv_texels_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones, 0, 0.0, r0, s0);
    bv_texels_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones, 1, 0.0, r1, s1);
    bv_texels_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones, 2, 0.0, r2, s2);
    float4x4 p4 = bv_pivots(BV_TEXTURE bones);
    bv_matrix(r0, r1, r2, p4, weights, position, normal, tangent, out_position, out_normal, out_tangent);
    out_previous_position = bv_matrix_point(s0, s1, s2, p4, weights, position);
//#endif
//#if dqs
    float4x4 r4, pr4, d4, pd4;
    bv_texels_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones, 0, float4(0.0, 0.0, 0.0, 1.0),
                     r4, pr4);
    bv_texels_motion(BV_TEXTURE row_a, row_b, u, prev_a, prev_b, prev_u, bones, 1, 0.0, d4, pd4);
    float4 br, bd, pbr, pbd;
    bv_dqs_blend(r4, d4, weights, br, bd);
    bv_dqs_blend(pr4, pd4, weights, pbr, pbd);
    out_position = bv_dqs_point(br, bd, position);
    out_previous_position = bv_dqs_point(pbr, pbd, position);
    out_normal = normalize(bv_rotate(br, normal));
    out_tangent = normalize(bv_rotate(br, tangent));
//#endif
}

// --- sockets ---
//#if sockets
// Sockets: a bone's animated transform, for a prop drawn beside the crowd that follows a hand.
// BV_BIND: each bone's bind matrix [L | o] (bone → mesh space at rest, bonevat.json bones[i].bind),
// transposed: its rows are L's columns L0, L1, L2 and (o, 1).
// bv_bind(bone) returns it. A host that holds the table in a buffer or a texture instead (a table
// of many bones as a constant compiles slowly on some drivers) asks for the library without it
// (bonevat.shaders.specialize(..., bind_table=False)) and declares its own bv_bind before it.
#define BV_SOCKETS 1  // this library has bv_bone_transform
//#endif
//#if sockets-table
static const float4x4 BV_BIND[@BONES@] = {@BINDS@};

float4x4 bv_bind(uint bone)
{
    float4x4 binds[@BONES@] = BV_BIND;  // one copy of the table, indexed once (as bv_pivots does)
    return binds[bone];
}
//#endif
//#if sockets

// Bone `bone`'s transform at clip-local time t, bone space → model space: G = D · bind, D the
// transform the bone skins with (frames found and blended as bv_skin does), as
// bonevat.decode.bone_transform computes it; row i of the result is G's row i. A prop vertex x
// authored in the bone's space is drawn at mul(G, float4(x, 1.0)).xyz; with the prop's offset O
// (bone space), at mul(mul(G, O), float4(x, 1.0)).
float4x4 bv_bone_transform(BV_TEXTURE_IN uint bone, int clip, float t, bool do_loop)
{
    uint row_a, row_b;
    float u;
    bv_frame(clip, t, do_loop, row_a, row_b, u);
    float4x4 b = bv_bind(bone);
//#endif
//#if sockets-lbs
    // D x = s R (x - p) + p + m: G's columns s R L_j, its origin p + m + s R (o - p)
    float4 m = bv_texel(BV_TEXTURE row_a, row_b, u, bone, 0);
    float4 q = bv_texel(BV_TEXTURE row_a, row_b, u, bone, 1);
    q *= rsqrt(dot(q, q));
    float3 p = BV_PIVOT[bone].xyz;
    return transpose(float4x4(float4(m.w * bv_rotate(q, b[0].xyz), 0.0), float4(m.w * bv_rotate(q, b[1].xyz), 0.0),
                              float4(m.w * bv_rotate(q, b[2].xyz), 0.0),
                              float4(p + m.xyz + m.w * bv_rotate(q, b[3].xyz - p), 1.0)));
//#endif
//#if sockets-matrix
    // D x = A (x - p) + p + m, the rows [A | m] stored: G's columns A L_j, its origin p + m + A (o - p)
    float4x4 rows = float4x4(bv_texel(BV_TEXTURE row_a, row_b, u, bone, 0), bv_texel(BV_TEXTURE row_a, row_b, u, bone, 1),
                             bv_texel(BV_TEXTURE row_a, row_b, u, bone, 2), float4(0.0, 0.0, 0.0, 1.0));
    float3 p = BV_PIVOT[bone].xyz;
    float4x4 g = mul(rows, transpose(float4x4(b[0], b[1], b[2], float4(b[3].xyz - p, 1.0))));
    g[0].w += p.x;
    g[1].w += p.y;
    g[2].w += p.z;
    return g;
//#endif
//#if sockets-dqs
    // the dual quaternion normalised by its real part's norm: G's columns R L_j, its origin D(o)
    float4 r = bv_texel(BV_TEXTURE row_a, row_b, u, bone, 0);
    float4 d = bv_texel(BV_TEXTURE row_a, row_b, u, bone, 1);
    float inv = rsqrt(dot(r, r));
    r *= inv;
    d *= inv;
    return transpose(float4x4(float4(bv_rotate(r, b[0].xyz), 0.0), float4(bv_rotate(r, b[1].xyz), 0.0),
                              float4(bv_rotate(r, b[2].xyz), 0.0), float4(bv_dqs_point(r, d, b[3].xyz), 1.0)));
//#endif
//#if sockets
}
//#endif

// --- jointfade ---
//#if joint
// Joint-space cross-fades (docs/shaders.md, "Joint-space cross-fades"): a pose pass blends each
// fading instance's joints in their parents' space and composes the hierarchy into a pose row, one
// per fading slot, BV_JOINTS × BV_TEXELS_PER_BONE texels in the bake's own encoding (bone b's
// texel k at b * BV_TEXELS_PER_BONE + k of row `slot`); bv_skin_pose reads a slot's row.
static const int BV_JOINTS = @JOINTS@;
static const int BV_POSE_STRIDE = @JOINTS@ * @TEXELS_PER_BONE@;  // texels of one pose row
//#endif
//#if joint-guard
// bv_skin_pose is compiled only with BV_JOINT_POSE 1 (define it, and declare bv_pose, before
// this file): hosts that do not fade in joint space need not declare the pose rows.
#ifndef BV_JOINT_POSE
#define BV_JOINT_POSE 0
#endif
#if BV_JOINT_POSE
//#endif
//#if joint-draw
// Declare the pose rows (written by bv_pose_pass, row after row) before including this file:
//   StructuredBuffer<float4> bv_pose;
float4x4 bv_pose_texels(uint slot, uint4 bones, int k, float4 none)
{
    float4x4 m = float4x4(none, none, none, none);
    [unroll] for (int i = 0; i < BV_INFLUENCES; ++i)
        m[i] = bv_pose[slot * BV_POSE_STRIDE + bones[i] * BV_TEXELS_PER_BONE + k];
    return m;
}

// Skin one vertex of a fading instance with its slot's pose row: bv_skin after the fetch, one texel
// per influence and texel (no frame interpolation: the pass did it).
void bv_skin_pose(float3 position, float3 normal, float3 tangent, float4 color, float2 uv1, float2 uv2, uint slot,
                  out float3 out_position, out float3 out_normal, out float3 out_tangent)
{
    uint4 bones;
    float4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
//#endif
//#if joint-draw-lbs
    float4x4 m4 = bv_pose_texels(slot, bones, 0, 0.0);
    float4x4 q4 = bv_pose_texels(slot, bones, 1, float4(0.0, 0.0, 0.0, 1.0));
    bv_lbs(q4, m4, bv_pivots(BV_TEXTURE bones), weights, position, normal, tangent, out_position, out_normal,
           out_tangent);
//#endif
//#if joint-draw-matrix
    float4x4 r0 = bv_pose_texels(slot, bones, 0, 0.0);
    float4x4 r1 = bv_pose_texels(slot, bones, 1, 0.0);
    float4x4 r2 = bv_pose_texels(slot, bones, 2, 0.0);
    bv_matrix(r0, r1, r2, bv_pivots(BV_TEXTURE bones), weights, position, normal, tangent, out_position,
              out_normal, out_tangent);
//#endif
//#if joint-draw-dqs
    float4 br, bd;
    bv_dqs_blend(bv_pose_texels(slot, bones, 0, float4(0.0, 0.0, 0.0, 1.0)), bv_pose_texels(slot, bones, 1, 0.0),
                 weights, br, bd);
    out_position = bv_dqs_point(br, bd, position);
    out_normal = normalize(bv_rotate(br, normal));
    out_tangent = normalize(bv_rotate(br, tangent));
//#endif
//#if joint-draw
}
//#endif
//#if joint-guard
#endif
//#endif
//#if joint-pass
// The pose pass, as bonevat.decode.joint_pose_blend: one thread per (slot, bone); dispatch
// ceil(slots * BV_JOINTS / 64) groups. Bindings (declared at the top of this file):
//   t1 bv_bones, t2 bv_skeleton (the skeleton table, BV_JOINTS texels per row: row 0 (parent,
//   depth, 0, 0), rows 1-3 bind's rows, rows 4-6 bind⁻¹'s rows), t3 bv_fades (two texels per slot:
//   (clip_a, t_a, clip_b, t_b), (w, loop, 0, 0)), u4 bv_pose_out (BV_POSE_STRIDE texels per slot).
// Affine transforms are float3x4: rows (A row i, c_i), x' = A x + c.
float4 bv_skeleton_row(int r, int b)
{
    return bv_skeleton[r * BV_JOINTS + b];
}

float3x4 bv_affine(float3x3 a, float3 c)
{
    return float3x4(float4(a[0], c.x), float4(a[1], c.y), float4(a[2], c.z));
}

float3x3 bv_linear(float3x4 m)
{
    return (float3x3)m;
}

float3 bv_offset(float3x4 m)
{
    return float3(m[0].w, m[1].w, m[2].w);
}

float3x4 bv_compose(float3x4 a, float3x4 b)
{
    return bv_affine(mul(bv_linear(a), bv_linear(b)), mul(bv_linear(a), bv_offset(b)) + bv_offset(a));
}

// R(q / |q|) of a quaternion of any length.
float3x3 bv_rotation(float4 q)
{
    float k = 2.0 / dot(q, q);
    float x = q.x, y = q.y, z = q.z, w = q.w;
    return float3x3(1.0 - k * (y * y + z * z), k * (x * y - w * z), k * (x * z + w * y),
                    k * (x * y + w * z), 1.0 - k * (x * x + z * z), k * (y * z - w * x),
                    k * (x * z - w * y), k * (y * z + w * x), 1.0 - k * (x * x + y * y));
}

// The inverse of an affine transform: the linear part's by its cofactors.
float3x4 bv_affine_inverse(float3x4 m)
{
    float3x3 a = transpose(bv_linear(m));  // rows: the columns c0, c1, c2
    float3 r0 = cross(a[1], a[2]), r1 = cross(a[2], a[0]), r2 = cross(a[0], a[1]);
    float inv = 1.0 / dot(a[0], r0);
    float3x3 ai = float3x3(r0 * inv, r1 * inv, r2 * inv);
    return bv_affine(ai, -mul(ai, bv_offset(m)));
}

// The unit quaternion of a rotation matrix (Shepperd: the largest component first).
float4 bv_quat_of(float3x3 r)
{
    float m00 = r[0][0], m01 = r[0][1], m02 = r[0][2];
    float m10 = r[1][0], m11 = r[1][1], m12 = r[1][2];
    float m20 = r[2][0], m21 = r[2][1], m22 = r[2][2];
    float tr = m00 + m11 + m22;
    float4 q;
    if (tr > 0.0) {
        float s = sqrt(max(1.0 + tr, 0.0));
        q = float4((m21 - m12) * 0.5 / s, (m02 - m20) * 0.5 / s, (m10 - m01) * 0.5 / s, 0.5 * s);
    } else if (m00 >= m11 && m00 >= m22) {
        float s = sqrt(max(1.0 + m00 - m11 - m22, 0.0));
        q = float4(0.5 * s, (m01 + m10) * 0.5 / s, (m02 + m20) * 0.5 / s, (m21 - m12) * 0.5 / s);
    } else if (m11 >= m22) {
        float s = sqrt(max(1.0 + m11 - m00 - m22, 0.0));
        q = float4((m01 + m10) * 0.5 / s, 0.5 * s, (m12 + m21) * 0.5 / s, (m02 - m20) * 0.5 / s);
    } else {
        float s = sqrt(max(1.0 + m22 - m00 - m11, 0.0));
        q = float4((m02 + m20) * 0.5 / s, (m12 + m21) * 0.5 / s, 0.5 * s, (m10 - m01) * 0.5 / s);
    }
    return normalize(q);
}

// Slerp on the short arc; the angle from atan2 (accurate where acos is not), a lerp where it vanishes.
float4 bv_slerp(float4 a, float4 b, float w)
{
    b = dot(a, b) < 0.0 ? -b : b;
    float angle = 2.0 * atan2(length(a - b), length(a + b));
    float s = sin(angle);
    float ka = 1.0 - w, kb = w;
    if (s >= 1e-6) {
        ka = sin((1.0 - w) * angle) / s;
        kb = sin(w * angle) / s;
    }
    return normalize(ka * a + kb * b);
}

// A linear part as R(q) · S: q of its column-normalised matrix, S = R(q)ᵀ M.
void bv_split(float3x3 m, out float4 q, out float3x3 s)
{
    float3x3 c = transpose(m);  // rows: m's columns
    q = bv_quat_of(transpose(float3x3(normalize(c[0]), normalize(c[1]), normalize(c[2]))));
    s = mul(transpose(bv_rotation(q)), m);
}

// The joint-space blend of two parent-relative transforms.
float3x4 bv_blend_local(float3x4 la, float3x4 lb, float w)
{
    float4 qa, qb;
    float3x3 sa, sb;
    bv_split(bv_linear(la), qa, sa);
    bv_split(bv_linear(lb), qb, sb);
    float3x3 s = float3x3(lerp(sa[0], sb[0], w), lerp(sa[1], sb[1], w), lerp(sa[2], sb[2], w));
    return bv_affine(mul(bv_rotation(bv_slerp(qa, qb, w)), s), lerp(bv_offset(la), bv_offset(lb), w));
}

// Bone b's world G = D · bind at frame (row_a, row_b, u), D read as one influence of weight 1 reads it
// (the pivot from the texture's pivot row: one fetch, where indexing the constant table copies it).
float3x4 bv_pose_world(uint row_a, uint row_b, float u, int b)
{
    float3x4 bind = float3x4(bv_skeleton_row(1, b), bv_skeleton_row(2, b), bv_skeleton_row(3, b));
//#endif
//#if joint-pass-lbs
    float4 m = bv_texel(row_a, row_b, u, b, 0);
    float3x3 a = bv_rotation(bv_texel(row_a, row_b, u, b, 1)) * m.w;
    float3 p = bv_fetch(BV_PIVOT_ROW, b, 0).xyz;
    float3x4 d = bv_affine(a, p + m.xyz - mul(a, p));
//#endif
//#if joint-pass-matrix
    float3x4 rows = float3x4(bv_texel(row_a, row_b, u, b, 0), bv_texel(row_a, row_b, u, b, 1),
                             bv_texel(row_a, row_b, u, b, 2));
    float3x3 a = bv_linear(rows);
    float3 p = bv_fetch(BV_PIVOT_ROW, b, 0).xyz;
    float3x4 d = bv_affine(a, p + bv_offset(rows) - mul(a, p));
//#endif
//#if joint-pass-dqs
    float4 r = bv_texel(row_a, row_b, u, b, 0);
    float inv = rsqrt(dot(r, r));
    float4 br = r * inv, bd = bv_texel(row_a, row_b, u, b, 1) * inv;
    float3x4 d = bv_affine(bv_rotation(br), bv_dqs_point(br, bd, float3(0.0, 0.0, 0.0)));
//#endif
//#if joint-pass
    return bv_compose(d, bind);
}

// The texels of bone b in a fade's pose (rows 0.. of the result): the locals of b and its
// ancestors blended, composed, and D = G · bind⁻¹ in the bake's encoding, as
// bonevat.decode.joint_texels writes it.
float4x4 bv_pose_bone(uint fa_a, uint fa_b, float fa_u, uint fb_a, uint fb_b, float fb_u, float w, int bone)
{
    float3x4 ga = bv_pose_world(fa_a, fa_b, fa_u, bone);
    float3x4 gb = bv_pose_world(fb_a, fb_b, fb_u, bone);
    float3x4 g = float3x4(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0);
    int j = bone;
    for (int step = 0; step <= BV_JOINTS; ++step) {  // bounded: a bone has fewer ancestors than bones
        int parent = (int)bv_skeleton_row(0, j).x;
        if (parent < 0) {
            g = bv_compose(bv_blend_local(ga, gb, w), g);
            break;
        }
        float3x4 pa = bv_pose_world(fa_a, fa_b, fa_u, parent);
        float3x4 pb = bv_pose_world(fb_a, fb_b, fb_u, parent);
        g = bv_compose(bv_blend_local(bv_compose(bv_affine_inverse(pa), ga), bv_compose(bv_affine_inverse(pb), gb), w),
                       g);
        ga = pa;
        gb = pb;
        j = parent;
    }
    float3x4 d = bv_compose(g, float3x4(bv_skeleton_row(4, bone), bv_skeleton_row(5, bone), bv_skeleton_row(6, bone)));
    float3x3 a = bv_linear(d);
//#endif
//#if joint-pass-matrix
    float3 p = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
    float3 moved = mul(a, p) + bv_offset(d) - p;
    return float4x4(float4(a[0], moved.x), float4(a[1], moved.y), float4(a[2], moved.z), 0.0, 0.0, 0.0, 0.0);
//#endif
//#if joint-pass-lbs
    float s = sqrt((dot(a[0], a[0]) + dot(a[1], a[1]) + dot(a[2], a[2])) / 3.0);
    float4 q = bv_quat_of(a * (1.0 / s));
    q = q.w < 0.0 ? -q : q;
    float3 p = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
    return float4x4(float4(mul(a, p) + bv_offset(d) - p, s), q, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
//#endif
//#if joint-pass-dqs
    float s = sqrt((dot(a[0], a[0]) + dot(a[1], a[1]) + dot(a[2], a[2])) / 3.0);
    float4 q = bv_quat_of(a * (1.0 / s));
    q = q.w < 0.0 ? -q : q;
    float3 t = 0.5 * bv_offset(d);  // the dual part ½ (t, 0) ⊗ q
    return float4x4(q, float4(q.w * t + cross(t, q.xyz), -dot(t, q.xyz)), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
//#endif
//#if joint-pass
}

[numthreads(64, 1, 1)]
void bv_pose_pass(uint3 id : SV_DispatchThreadID)
{
    int slot = (int)id.x / BV_JOINTS;
    int bone = (int)id.x % BV_JOINTS;
    uint fades, stride;
    bv_fades.GetDimensions(fades, stride);
    if (slot >= (int)(fades / 2))
        return;
    float4 f0 = bv_fades[2 * slot];
    float4 f1 = bv_fades[2 * slot + 1];
    bool do_loop = f1.y > 0.5;
    uint aa, ab, ba, bb;
    float au, bu;
    bv_frame((int)f0.x, f0.y, do_loop, aa, ab, au);
    bv_frame((int)f0.z, f0.w, do_loop, ba, bb, bu);
    float4x4 texels = bv_pose_bone(aa, ab, au, ba, bb, bu, f1.x, bone);
    for (int k = 0; k < BV_TEXELS_PER_BONE; ++k)
        bv_pose_out[slot * BV_POSE_STRIDE + bone * BV_TEXELS_PER_BONE + k] = texels[k];
}
//#endif
