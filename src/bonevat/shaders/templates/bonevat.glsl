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

// Texel k of a bone in a row: the slot's first texel's address, then k to the right (a slot's
// texels never straddle two lines).
vec4 bv_fetch(int row, int bone, int k) {
    @ADDRESS@
    return texelFetch(bv_bones, bv_row_origin(ivec2(x, y)) + ivec2(k, 0), 0);
}
//#if pivot

// Each bone's pivot p (xyz; w = 0), as the texture's pivot row holds it: constants of the shader,
// so that skinning fetches no texel for them. Define BV_PIVOT_FETCH 1 to read the pivot row instead.
#ifndef BV_PIVOT_FETCH
#define BV_PIVOT_FETCH 0
#endif
const int BV_SLOTS = @SLOTS@;
const vec4 BV_PIVOT[BV_SLOTS] = vec4[BV_SLOTS](@PIVOTS@);

// The pivots of the four influences' bones: column i is influence i's (0 past BV_INFLUENCES).
mat4 bv_pivots(ivec4 bones) {
    mat4 p = mat4(0.0);
#if BV_PIVOT_FETCH
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) p[i] = vec4(bv_fetch(BV_PIVOT_ROW, bones[i], 0).xyz, 0.0);
#else
    vec4 pivots[BV_SLOTS] = BV_PIVOT;  // one copy of the table, indexed four times
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) p[i] = pivots[bones[i]];
#endif
    return p;
}
//#endif

// Per clip: (first row, last frame, rate, span: frames per loop, period × rate), the tables above in
// one; a clip of one frame, or with no period to loop over, has rate 0 and span 1 here, so that it
// holds its first frame.
const vec4 BV_CLIP[BV_CLIPS] = vec4[BV_CLIPS](@CLIP_TABLE@);
//#if sections

// Frames in sections (bonevat.json clips[].sections, docs/frame-rates.md): from key interval K on,
// frame F is on key K and each key interval holds m frames, so the frame at key-interval time x is
// (F − K·m) + x·m. Per clip @SECTION_ROWS@ rows (F − K·m, m), and the first keys K of its sections
// after the first in BV_SECTION_KEY (1e30 for unused rows): the row is the count of those at or
// before x. A clip of even frames has one row, (0, 1), and counts frames as its key intervals.
@SECTION_KEY_DECL@
const vec2 BV_SECTION[@SECTION_ROWS@ * BV_CLIPS] = vec2[@SECTION_ROWS@ * BV_CLIPS](@SECTIONS@);

// Key-interval time x (≥ 0) → frame number: the last of the clip's sections starting at or before x.
float bv_section_frame(int clip, float x) {
    @SECTION_ROW@
    vec2 s = BV_SECTION[@SECTION_ROWS@ * clip + int(n)];
    return s.x + x * s.y;
}
//#endif

// Clip-local time t (seconds) → texture rows of the two frames around it and the blend fraction.
// Frame numbers are exact in float (< 2^24).
void bv_frame(int clip, float t, bool loop, out int row_a, out int row_b, out float u) {
    vec4 c = BV_CLIP[clip];
    // the frame number: mod(t, period) × rate, as mod(t × rate, span) (mod: x - c.w floor(x / c.w))
    float f = loop ? mod(t * c.z, c.w) : clamp(t, 0.0, BV_DURATION[clip]) * c.z;
//#if sections
    f = bv_section_frame(clip, f);  // c.z counted key intervals
//#endif
    // held at the end: the last frame itself, not duration × rate rounded a hair below it
    f = (loop || t < BV_DURATION[clip]) ? f : c.y;
    float a = min(floor(f), c.y);
    u = min(f - a, 1.0);
    float row = c.x + a;
    row_a = int(row);
    row_b = int(mix(loop ? c.x : row, row + 1.0, a < c.y));  // the next frame, or the first / last
}

// Per-instance playback: the clip's local time from the scene time, computed on the GPU.
float bv_clip_time(float time, float start, float speed) {
    return (time - start) * speed;
}

void bv_influences(vec4 color, vec2 uv1, vec2 uv2, out ivec4 bones, out vec4 weights) {
    weights = color;
    weights.w = 1.0 - dot(color, vec4(1.0, 1.0, 1.0, 0.0));
//#if compact7
    ivec2 xy = ivec2(uv1 + 0.5);
    ivec2 high = xy >> ivec2(7);
    int a = int(color.a * 255.0 + 0.5);
    bones = ivec4(a & 127, xy & ivec2(127), ((high.x << 4) | high.y) & 127);
    // w0's two low bits e = b + 2c (b: bit 7 of the alpha byte, c: bit 10 of uv1.x, both unused
    // by the indices) move e / 1020 from w1 to w0
    weights += dot(step(vec2(127.5 / 255.0, 1023.5), vec2(color.a, uv1.x)),
                   vec2(1.0 / 1020.0, 2.0 / 1020.0)) * vec4(1.0, -1.0, 0.0, 0.0);
//#endif
//#if wide11
    bones = ivec4(int(uv1.x + 0.5), int(uv1.y + 0.5), int(uv2.x + 0.5), int(uv2.y + 0.5));
//#endif
#if BV_INFLUENCES < 4
    float kept = weights[0];  // influence LOD: renormalise the strongest BV_INFLUENCES
    BV_UNROLL for (int i = 1; i < BV_INFLUENCES; ++i) kept += weights[i];
    weights /= kept;
    BV_UNROLL for (int i = BV_INFLUENCES; i < 4; ++i) weights[i] = 0.0;
#endif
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

// Texel k of the four influences' bones, blended between the two frames: column i is influence i's
// (`none` past BV_INFLUENCES, where the weight is 0).
mat4 bv_texels(int row_a, int row_b, float u, ivec4 bones, int k, vec4 none) {
    mat4 m = mat4(none, none, none, none);
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) m[i] = bv_texel(row_a, row_b, u, bones[i], k);
    return m;
}

// The four influences are skinned together: column i of each mat4 below is influence i's texel,
// and a sum over the influences weighted by a vec4 is one matrix-vector product.
//#if lbs
// Linear blend skinning, as bonevat.decode.skin_lbs. Bone i moves a point x to
// s R (x - p) + p + m (m: motion D(p) - p, s: uniform scale; q4, m4 and p4 hold q, (m, s), (p, 0)),
// and its rotation, from the quaternion q = (v, q.w) as blended (not normalised), is
//   R l = l + k (q.w t + v × t),  t = v × l,  k = 2 / |q|²,
// so that, with Σ w = 1, the point is x + Σ (g - w) l + Σ g k (q.w t + v × t) + Σ w m (g = w s,
// l = x - p): sums over the influences of one vector each, weighted, one matrix-vector product each.
//
// Such vectors are held side by side in a mat4x3 (column i: influence i's). Godot's shading language
// has square matrices only: its profile defines BV_MAT4X3 0, and a mat4 holds them, its columns' w
// never read (the .xyz below are no-ops in a mat4x3), a direction d multiplying it as (d, 0).
#ifndef BV_MAT4X3
#define BV_MAT4X3 1
#endif
#if BV_MAT4X3
#define bv_mat4x3 mat4x3
#define bv_column(v) (v)
#define bv_xyz4(m) mat4x3(m)
#define bv_direction(d) (d)
#else
#define bv_mat4x3 mat4
#define bv_column(v) (v).xyzz
#define bv_xyz4(m) (m)
#define bv_direction(d) vec4(d, 0.0)
#endif

vec4 bv_lbs_k(mat4 q4) {
    return 2.0 / vec4(dot(q4[0], q4[0]), dot(q4[1], q4[1]), dot(q4[2], q4[2]), dot(q4[3], q4[3]));
}

// Σ_i w_i (s_i R_i (x - p_i) + p_i + m_i), as above.
vec3 bv_lbs_point(mat4 q4, mat4 m4, mat4 p4, vec4 k, vec4 w, vec3 x) {
    bv_mat4x3 v = bv_xyz4(q4);  // v_i
    bv_mat4x3 l = bv_mat4x3(bv_column(x - p4[0].xyz), bv_column(x - p4[1].xyz), bv_column(x - p4[2].xyz),
                            bv_column(x - p4[3].xyz));
    bv_mat4x3 t = bv_mat4x3(bv_column(cross(v[0].xyz, l[0].xyz)), bv_column(cross(v[1].xyz, l[1].xyz)),
                            bv_column(cross(v[2].xyz, l[2].xyz)), bv_column(cross(v[3].xyz, l[3].xyz)));
    bv_mat4x3 vt = bv_mat4x3(bv_column(cross(v[0].xyz, t[0].xyz)), bv_column(cross(v[1].xyz, t[1].xyz)),
                             bv_column(cross(v[2].xyz, t[2].xyz)), bv_column(cross(v[3].xyz, t[3].xyz)));
    vec4 g = w * (vec4(0.0, 0.0, 0.0, 1.0) * m4);  // w_i s_i
    vec4 gk = g * k;
    vec4 b = gk * (vec4(0.0, 0.0, 0.0, 1.0) * q4);  // g_i k_i q_i.w
    return x + (l * (g - w)).xyz + (t * b).xyz + (vt * gk).xyz + (m4 * w).xyz;
}

// Σ_i w_i R_i d for a direction d: R d = c d + k q.w (v × d) + k v (v · d), c = k q.w² - 1, so
// Σ w R d = c d + a × d + Σ w k v (v · d) with c = Σ w c_i and a = Σ w k q.w v.
vec3 bv_lbs_direction(bv_mat4x3 v, vec4 wk, float c, vec3 a, vec3 d) {
    return c * d + cross(a, d) + (v * (wk * (bv_direction(d) * v))).xyz;
}

void bv_lbs(mat4 q4, mat4 m4, mat4 p4, vec4 w, vec3 position, vec3 normal, vec3 tangent,
            out vec3 out_position, out vec3 out_normal, out vec3 out_tangent) {
#if BV_INFLUENCES == 1
    vec4 q = q4[0] * inversesqrt(dot(q4[0], q4[0]));  // one influence, weight 1: its bone alone
    out_position = m4[0].w * bv_rotate(q, position - p4[0].xyz) + p4[0].xyz + m4[0].xyz;
    out_normal = normalize(bv_rotate(q, normal));
    out_tangent = normalize(bv_rotate(q, tangent));
#else
    vec4 k = bv_lbs_k(q4);
    vec4 qw = vec4(0.0, 0.0, 0.0, 1.0) * q4;  // q_i.w
    bv_mat4x3 v = bv_xyz4(q4);
    vec4 wk = w * k;
    vec4 b = wk * qw;
    float c = dot(b, qw) - 1.0;  // Σ w (k q.w² - 1), Σ w = 1
    vec3 a = (v * b).xyz;
    out_position = bv_lbs_point(q4, m4, p4, k, w, position);
    out_normal = normalize(bv_lbs_direction(v, wk, c, a, normal));
    out_tangent = normalize(bv_lbs_direction(v, wk, c, a, tangent));
#endif
}
//#endif
//#if matrix
// Bone i moves x to A (x - p) + p + t, [A | t] its stored rows (columns of r0, r1, r2: row 0, 1, 2 of
// each influence). The rows blended over the influences skin the directions, and x - p_i is
// split into x, shared, and p_i, per influence.
vec3 bv_matrix_point(mat4 r0, mat4 r1, mat4 r2, mat4 p4, vec4 w, vec3 x) {
    mat4 blend = mat4(r0 * w, r1 * w, r2 * w, vec4(0.0));
    mat4 ap = mat4(0.0);  // column i: A_i p_i - p_i
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) {
        ap[i] = p4[i] * mat4(r0[i], r1[i], r2[i], vec4(0.0)) - p4[i];
    }
    return (vec4(x, 1.0) * blend - ap * w).xyz;
}

void bv_matrix(mat4 r0, mat4 r1, mat4 r2, mat4 p4, vec4 w, vec3 position, vec3 normal, vec3 tangent,
               out vec3 out_position, out vec3 out_normal, out vec3 out_tangent) {
    mat4 blend = mat4(r0 * w, r1 * w, r2 * w, vec4(0.0));
    out_position = bv_matrix_point(r0, r1, r2, p4, w, position);
    out_normal = normalize((vec4(normal, 0.0) * blend).xyz);
    out_tangent = normalize((vec4(tangent, 0.0) * blend).xyz);
}
//#endif
//#if dqs
// Dual quaternion skinning: the real (r4) and dual (d4) parts blended with the weights, each
// influence's sign flipped where its real part is antipodal to the first's; normalised by the real
// norm. Returns the blended (real, dual).
void bv_dqs_blend(mat4 r4, mat4 d4, vec4 w, out vec4 br, out vec4 bd) {
    vec4 sw = mix(w, -w, lessThan(r4[0] * r4, vec4(0.0)));  // antipodality fix vs the first
    br = r4 * sw;
    bd = d4 * sw;
    float inv = inversesqrt(dot(br, br));
    br *= inv;
    bd *= inv;
}

vec3 bv_dqs_point(vec4 br, vec4 bd, vec3 position) {
    return bv_rotate(br, position) + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
}
//#endif

// Skin one vertex at clip-local time t. Normal and tangent (xyz) are rotated, not translated.
void bv_skin(vec3 position, vec3 normal, vec3 tangent, vec4 color, vec2 uv1, vec2 uv2,
             int clip, float t, bool loop,
             out vec3 out_position, out vec3 out_normal, out vec3 out_tangent) {
    ivec4 bones;
    vec4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
    int row_a, row_b;
    float u;
    bv_frame(clip, t, loop, row_a, row_b, u);
//#if lbs
    mat4 m4 = bv_texels(row_a, row_b, u, bones, 0, vec4(0.0));  // D(pivot) - pivot, uniform scale
    mat4 q4 = bv_texels(row_a, row_b, u, bones, 1, vec4(0.0, 0.0, 0.0, 1.0));
    bv_lbs(q4, m4, bv_pivots(bones), weights, position, normal, tangent, out_position, out_normal,
           out_tangent);
//#endif
//#if matrix
    mat4 r0 = bv_texels(row_a, row_b, u, bones, 0, vec4(0.0));
    mat4 r1 = bv_texels(row_a, row_b, u, bones, 1, vec4(0.0));
    mat4 r2 = bv_texels(row_a, row_b, u, bones, 2, vec4(0.0));
    bv_matrix(r0, r1, r2, bv_pivots(bones), weights, position, normal, tangent, out_position, out_normal,
              out_tangent);
//#endif
//#if dqs
    vec4 br, bd;
    bv_dqs_blend(bv_texels(row_a, row_b, u, bones, 0, vec4(0.0, 0.0, 0.0, 1.0)),
                 bv_texels(row_a, row_b, u, bones, 1, vec4(0.0)), weights, br, bd);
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
mat4 bv_pose_mix(mat4 a, mat4 b, float w) {
    return mat4(mix(a[0], b[0], w), mix(a[1], b[1], w), mix(a[2], b[2], w), mix(a[3], b[3], w));
}

// B's columns negated where their dot product with A's (of `sa`, `sb`) is negative: the short arc.
mat4 bv_short_arc(mat4 sa, mat4 sb, mat4 b) {
    vec4 d = vec4(dot(sa[0], sb[0]), dot(sa[1], sb[1]), dot(sa[2], sb[2]), dot(sa[3], sb[3]));
    vec4 s = mix(vec4(1.0), vec4(-1.0), lessThan(d, vec4(0.0)));
    return mat4(s.x * b[0], s.y * b[1], s.z * b[2], s.w * b[3]);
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
//#if lbs
    mat4 m4 = bv_pose_mix(bv_texels(a0, a1, ua, bones, 0, vec4(0.0)), bv_texels(b0, b1, ub, bones, 0, vec4(0.0)),
                          w);  // D(pivot) - pivot, uniform scale
    mat4 qa = bv_texels(a0, a1, ua, bones, 1, vec4(0.0, 0.0, 0.0, 1.0));
    mat4 qb = bv_texels(b0, b1, ub, bones, 1, vec4(0.0, 0.0, 0.0, 1.0));
    mat4 q4 = bv_pose_mix(qa, bv_short_arc(qa, qb, qb), w);
    bv_lbs(q4, m4, bv_pivots(bones), weights, position, normal, tangent, out_position, out_normal,
           out_tangent);
//#endif
//#if matrix
    mat4 r0 = bv_pose_mix(bv_texels(a0, a1, ua, bones, 0, vec4(0.0)), bv_texels(b0, b1, ub, bones, 0, vec4(0.0)), w);
    mat4 r1 = bv_pose_mix(bv_texels(a0, a1, ua, bones, 1, vec4(0.0)), bv_texels(b0, b1, ub, bones, 1, vec4(0.0)), w);
    mat4 r2 = bv_pose_mix(bv_texels(a0, a1, ua, bones, 2, vec4(0.0)), bv_texels(b0, b1, ub, bones, 2, vec4(0.0)), w);
    bv_matrix(r0, r1, r2, bv_pivots(bones), weights, position, normal, tangent, out_position, out_normal,
              out_tangent);
//#endif
//#if dqs
    mat4 ra = bv_texels(a0, a1, ua, bones, 0, vec4(0.0, 0.0, 0.0, 1.0));
    mat4 rb = bv_texels(b0, b1, ub, bones, 0, vec4(0.0, 0.0, 0.0, 1.0));
    mat4 da = bv_texels(a0, a1, ua, bones, 1, vec4(0.0));
    mat4 db = bv_texels(b0, b1, ub, bones, 1, vec4(0.0));
    vec4 br, bd;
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

// bv_texels at both times.
void bv_texels_motion(int row_a, int row_b, float u, int prev_a, int prev_b, float prev_u, ivec4 bones,
                      int k, vec4 none, out mat4 now, out mat4 prev) {
    now = mat4(none, none, none, none);
    prev = now;
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) {
        vec4 a, b;
        bv_texel_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones[i], k, a, b);
        now[i] = a;
        prev[i] = b;
    }
}

// bv_skin at clip-local time t, plus the position at t - dt (the previous frame's clip time).
void bv_skin_motion(vec3 position, vec3 normal, vec3 tangent, vec4 color, vec2 uv1, vec2 uv2,
                    int clip, float t, float dt, bool loop,
                    out vec3 out_position, out vec3 out_previous_position, out vec3 out_normal,
                    out vec3 out_tangent) {
    ivec4 bones;
    vec4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
    int row_a, row_b, prev_a, prev_b;
    float u, prev_u;
    bv_frame(clip, t, loop, row_a, row_b, u);
    bv_frame(clip, t - dt, loop, prev_a, prev_b, prev_u);
//#if lbs
    mat4 m4, pm4, q4, pq4;
    bv_texels_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones, 0, vec4(0.0), m4, pm4);
    bv_texels_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones, 1, vec4(0.0, 0.0, 0.0, 1.0), q4, pq4);
    mat4 p4 = bv_pivots(bones);
    bv_lbs(q4, m4, p4, weights, position, normal, tangent, out_position, out_normal, out_tangent);
    out_previous_position = bv_lbs_point(pq4, pm4, p4, bv_lbs_k(pq4), weights, position);
//#endif
//#if matrix
    mat4 r0, r1, r2, s0, s1, s2;
    bv_texels_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones, 0, vec4(0.0), r0, s0);
    bv_texels_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones, 1, vec4(0.0), r1, s1);
    bv_texels_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones, 2, vec4(0.0), r2, s2);
    mat4 p4 = bv_pivots(bones);
    bv_matrix(r0, r1, r2, p4, weights, position, normal, tangent, out_position, out_normal, out_tangent);
    out_previous_position = bv_matrix_point(s0, s1, s2, p4, weights, position);
//#endif
//#if dqs
    mat4 r4, pr4, d4, pd4;
    bv_texels_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones, 0, vec4(0.0, 0.0, 0.0, 1.0), r4, pr4);
    bv_texels_motion(row_a, row_b, u, prev_a, prev_b, prev_u, bones, 1, vec4(0.0), d4, pd4);
    vec4 br, bd, pbr, pbd;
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
// its columns L0, L1, L2 and (o, 1).
// bv_bind(bone) returns it. A host that holds the table in a buffer or a texture instead (a table
// of many bones as a constant compiles slowly on some drivers) asks for the library without it
// (bonevat.shaders.specialize(..., bind_table=False)) and declares its own bv_bind before it.
#define BV_SOCKETS 1  // this library has bv_bone_transform
//#endif
//#if sockets-table
const mat4 BV_BIND[@BONES@] = mat4[@BONES@](@BINDS@);

mat4 bv_bind(int bone) {
    mat4 binds[@BONES@] = BV_BIND;  // one copy of the table, indexed once (as bv_pivots does)
    return binds[bone];
}
//#endif
//#if sockets

// Bone `bone`'s transform at clip-local time t, bone space → model space: G = D · bind, D the
// transform the bone skins with (frames found and blended as bv_skin does), as
// bonevat.decode.bone_transform computes it. A prop vertex x authored in the bone's space is drawn
// at (G * vec4(x, 1.0)).xyz; with the prop's offset O (bone space), at G * O * vec4(x, 1.0).
mat4 bv_bone_transform(int bone, int clip, float t, bool loop) {
    int row_a, row_b;
    float u;
    bv_frame(clip, t, loop, row_a, row_b, u);
    mat4 b = bv_bind(bone);
//#endif
//#if sockets-lbs
    // D x = s R (x - p) + p + m: G's columns s R L_j, its origin p + m + s R (o - p)
    vec4 m = bv_texel(row_a, row_b, u, bone, 0);
    vec4 q = bv_texel(row_a, row_b, u, bone, 1);
    q *= inversesqrt(dot(q, q));
    vec3 p = BV_PIVOT[bone].xyz;
    return mat4(vec4(m.w * bv_rotate(q, b[0].xyz), 0.0), vec4(m.w * bv_rotate(q, b[1].xyz), 0.0),
                vec4(m.w * bv_rotate(q, b[2].xyz), 0.0), vec4(p + m.xyz + m.w * bv_rotate(q, b[3].xyz - p), 1.0));
//#endif
//#if sockets-matrix
    // D x = A (x - p) + p + m, the rows [A | m] stored: G's columns A L_j, its origin p + m + A (o - p)
    mat4 rows = mat4(bv_texel(row_a, row_b, u, bone, 0), bv_texel(row_a, row_b, u, bone, 1),
                     bv_texel(row_a, row_b, u, bone, 2), vec4(0.0, 0.0, 0.0, 1.0));
    vec3 p = BV_PIVOT[bone].xyz;
    mat4 g = transpose(rows) * mat4(b[0], b[1], b[2], vec4(b[3].xyz - p, 1.0));
    g[3].xyz += p;
    return g;
//#endif
//#if sockets-dqs
    // the dual quaternion normalised by its real part's norm: G's columns R L_j, its origin D(o)
    vec4 r = bv_texel(row_a, row_b, u, bone, 0);
    vec4 d = bv_texel(row_a, row_b, u, bone, 1);
    float inv = inversesqrt(dot(r, r));
    r *= inv;
    d *= inv;
    return mat4(vec4(bv_rotate(r, b[0].xyz), 0.0), vec4(bv_rotate(r, b[1].xyz), 0.0),
                vec4(bv_rotate(r, b[2].xyz), 0.0), vec4(bv_dqs_point(r, d, b[3].xyz), 1.0));
//#endif
//#if sockets
}
//#endif

// --- jointfade ---
//#if joint
// Joint-space cross-fades (docs/shaders.md, "Joint-space cross-fades"): a pose pass blends each
// fading instance's joints in their parents' space and composes the hierarchy into a pose row, one
// per fading slot, BV_JOINTS × BV_TEXELS_PER_BONE texels in the bake's own encoding (bone b's
// texel k at x = b * BV_TEXELS_PER_BONE + k, y = slot); bv_skin_pose reads a slot's row.
const int BV_JOINTS = @JOINTS@;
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
// Declare the pose rows' texture (rgba32f, written by the pose pass; read with texelFetch) before
// this file: uniform highp sampler2D bv_pose;
mat4 bv_pose_texels(int slot, ivec4 bones, int k, vec4 none) {
    mat4 m = mat4(none, none, none, none);
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) m[i] = texelFetch(bv_pose, ivec2(bones[i] * BV_TEXELS_PER_BONE + k, slot), 0);
    return m;
}

// Skin one vertex of a fading instance with its slot's pose row: bv_skin after the fetch, one texel
// per influence and texel (no frame interpolation: the pass did it).
void bv_skin_pose(vec3 position, vec3 normal, vec3 tangent, vec4 color, vec2 uv1, vec2 uv2, int slot,
                  out vec3 out_position, out vec3 out_normal, out vec3 out_tangent) {
    ivec4 bones;
    vec4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
//#endif
//#if joint-draw-lbs
    mat4 m4 = bv_pose_texels(slot, bones, 0, vec4(0.0));
    mat4 q4 = bv_pose_texels(slot, bones, 1, vec4(0.0, 0.0, 0.0, 1.0));
    bv_lbs(q4, m4, bv_pivots(bones), weights, position, normal, tangent, out_position, out_normal,
           out_tangent);
//#endif
//#if joint-draw-matrix
    mat4 r0 = bv_pose_texels(slot, bones, 0, vec4(0.0));
    mat4 r1 = bv_pose_texels(slot, bones, 1, vec4(0.0));
    mat4 r2 = bv_pose_texels(slot, bones, 2, vec4(0.0));
    bv_matrix(r0, r1, r2, bv_pivots(bones), weights, position, normal, tangent, out_position, out_normal,
              out_tangent);
//#endif
//#if joint-draw-dqs
    vec4 br, bd;
    bv_dqs_blend(bv_pose_texels(slot, bones, 0, vec4(0.0, 0.0, 0.0, 1.0)), bv_pose_texels(slot, bones, 1, vec4(0.0)),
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
