// bonevat @VERSION@ bone-texture skinning, WGSL. Generated for bake "@NAME@", mode @MODE@.
//
// The host declares the bone texture (rgba16float or rgba32float, read with textureLoad, no sampler):
//   @group(0) @binding(1) var bv_bones: texture_2d<f32>;
// and calls bv_skin() with the encoded mesh's attributes: COLOR_0 (unorm8x4, linear) = weights
// w0..w2 and packed index i0; TEXCOORD_1 (and TEXCOORD_2 for large skeletons) = packed indices.
// Set BV_INTERPOLATE to false to fetch one frame instead of blending two.
// BV_ROW_ORIGIN_TOP: true (default) when texel row 0 is the EXR's first scanline (wgpu/WebGPU,
// Vulkan, D3D, Unreal, Godot); false when the engine stored the image bottom-up (three.js's
// EXRLoader, Unity).

const BV_INTERPOLATE: bool = true;
// Influence LOD: 2 or 1 skins with the strongest 2 or 1 influences of each vertex (stored strongest
// first), renormalised; bonevat.json gives each mesh's error per count.
const BV_INFLUENCES: i32 = 4;
const BV_ROW_ORIGIN_TOP: bool = true;
const BV_HEIGHT: i32 = @HEIGHT@;
const BV_BLOCK_WIDTH: i32 = @BLOCK_WIDTH@;
const BV_TEXELS_PER_BONE: i32 = @TEXELS_PER_BONE@;
const BV_SLOTS_PER_ROW: i32 = @SLOTS_PER_ROW@;  // bones in one texture line
const BV_ROWS_PER_FRAME: i32 = @ROWS_PER_FRAME@;  // texture lines one frame spans
const BV_PIVOT_ROW: i32 = 0;
const BV_TEXTURE_ROWS: i32 = @TEXTURE_ROWS@;
const BV_FIRST_ROW = array<i32, @CLIPS@>(@FIRST_ROW@);
const BV_FRAMES = array<i32, @CLIPS@>(@FRAMES@);
const BV_RATE = array<f32, @CLIPS@>(@RATE@);
const BV_DURATION = array<f32, @CLIPS@>(@DURATION@);
const BV_PERIOD = array<f32, @CLIPS@>(@PERIOD@);

struct BvSkinned {
    position: vec3<f32>,
    normal: vec3<f32>,
    tangent: vec3<f32>,
}

struct BvFrame {
    row_a: i32,
    row_b: i32,
    u: f32,
}

// An EXR texel address (row 0 = first scanline) → the engine's texel address.
fn bv_row_origin(xy: vec2<i32>) -> vec2<i32> {
    if (BV_ROW_ORIGIN_TOP) {
        return xy;
    }
    return vec2<i32>(xy.x, BV_TEXTURE_ROWS - 1 - xy.y);
}

// Per clip: (first row, last frame, rate, span: frames per loop, period × rate), the tables above in
// one; a clip of one frame, or with no period to loop over, has rate 0 and span 1 here, so that it
// holds its first frame.
const BV_CLIP = array<vec4<f32>, @CLIPS@>(@CLIP_TABLE@);
//#if sections

// Frames in sections (bonevat.json clips[].sections, docs/frame-rates.md): from key interval K on,
// frame F is on key K and each key interval holds m frames, so the frame at key-interval time x is
// (F − K·m) + x·m. Per clip @SECTION_ROWS@ rows (F − K·m, m), and the first keys K of its sections
// after the first in BV_SECTION_KEY (1e30 for unused rows): the row is the count of those at or
// before x. A clip of even frames has one row, (0, 1), and counts frames as its key intervals.
@SECTION_KEY_DECL@
const BV_SECTION = array<vec2<f32>, @SECTION_ROWS@ * @CLIPS@>(@SECTIONS@);

// Key-interval time x (≥ 0) → frame number: the last of the clip's sections starting at or before x.
fn bv_section_frame(clip: i32, x: f32) -> f32 {
    @SECTION_ROW@
    let s = BV_SECTION[@SECTION_ROWS@ * clip + i32(n)];
    return s.x + x * s.y;
}
//#endif

// Texel k of a bone in a row: the slot's first texel's address, then k to the right (a slot's
// texels never straddle two lines).
fn bv_fetch(row: i32, bone: i32, k: i32) -> vec4<f32> {
    @ADDRESS@
    return textureLoad(bv_bones, bv_row_origin(vec2<i32>(x, y)) + vec2<i32>(k, 0), 0);
}
//#if pivot

// Each bone's pivot p (xyz; w = 0), as the texture's pivot row holds it: constants of the shader,
// so that skinning fetches no texel for them. Set BV_PIVOT_FETCH to true to read the pivot row instead.
const BV_PIVOT_FETCH: bool = false;
const BV_SLOTS: i32 = @SLOTS@;
const BV_PIVOT = array<vec4<f32>, @SLOTS@>(@PIVOTS@);

// The pivots of the four influences' bones: column i is influence i's (0 past BV_INFLUENCES).
fn bv_pivots(bones: vec4<i32>) -> mat4x4<f32> {
    var p = mat4x4<f32>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    for (var i = 0; i < BV_INFLUENCES; i++) {
        if (BV_PIVOT_FETCH) {
            p[i] = vec4<f32>(bv_fetch(BV_PIVOT_ROW, bones[i], 0).xyz, 0.0);
        } else {
            p[i] = BV_PIVOT[bones[i]];
        }
    }
    return p;
}
//#endif

// Clip-local time t (seconds) → texture rows of the two frames around it and the blend fraction.
// Frame numbers are exact in f32 (< 2^24).
fn bv_frame(clip: i32, t: f32, do_loop: bool) -> BvFrame {
    let c = BV_CLIP[clip];
    // the frame number: mod(t, period) × rate, as mod(t × rate, span)
    let x = t * c.z;
//#if !sections
    let local = select(clamp(t, 0.0, BV_DURATION[clip]) * c.z, x - c.w * floor(x / c.w), do_loop);
//#endif
//#if sections
    // c.z counts key intervals: the sections give the frame
    let local = bv_section_frame(clip, select(clamp(t, 0.0, BV_DURATION[clip]) * c.z, x - c.w * floor(x / c.w), do_loop));
//#endif
    // held at the end: the last frame itself, not duration × rate rounded a hair below it
    let f = select(c.y, local, do_loop || t < BV_DURATION[clip]);
    let a = min(floor(f), c.y);
    let u = min(f - a, 1.0);
    let row = c.x + a;
    // the next frame, or the first / last
    return BvFrame(i32(row), i32(select(select(row, c.x, do_loop), row + 1.0, a < c.y)), u);
}

// Per-instance playback: the clip's local time from the scene time, computed on the GPU.
fn bv_clip_time(time: f32, start: f32, speed: f32) -> f32 {
    return (time - start) * speed;
}

fn bv_bones_of(color: vec4<f32>, uv1: vec2<f32>, uv2: vec2<f32>) -> vec4<i32> {
//#if compact7
    let xy = vec2<i32>(uv1 + 0.5);
    let high = xy >> vec2<u32>(7u);
    let a = i32(color.a * 255.0 + 0.5);
    return vec4<i32>(a & 127, xy & vec2<i32>(127), ((high.x << 4u) | high.y) & 127);
//#endif
//#if wide11
    return vec4<i32>(i32(uv1.x + 0.5), i32(uv1.y + 0.5), i32(uv2.x + 0.5), i32(uv2.y + 0.5));
//#endif
}

// The weights w0..w3 (w3 = 1 - w0 - w1 - w2); with influence LOD the strongest BV_INFLUENCES,
// renormalised, and 0 past them.
fn bv_weights_of(color: vec4<f32>, uv1: vec2<f32>) -> vec4<f32> {
    var weights = vec4<f32>(color.xyz, 1.0 - dot(color, vec4<f32>(1.0, 1.0, 1.0, 0.0)));
//#if compact7
    // w0's two low bits e = b + 2c (b: bit 7 of the alpha byte, c: bit 10 of uv1.x, both unused
    // by the indices) move e / 1020 from w1 to w0
    weights += dot(step(vec2<f32>(127.5 / 255.0, 1023.5), vec2<f32>(color.a, uv1.x)),
                   vec2<f32>(1.0 / 1020.0, 2.0 / 1020.0)) * vec4<f32>(1.0, -1.0, 0.0, 0.0);
//#endif
    if (BV_INFLUENCES < 4) {
        var kept = weights[0];  // influence LOD: renormalise the strongest BV_INFLUENCES
        for (var i = 1; i < BV_INFLUENCES; i++) {
            kept += weights[i];
        }
        weights = weights / kept;
        for (var i = BV_INFLUENCES; i < 4; i++) {
            weights[i] = 0.0;
        }
    }
    return weights;
}

fn bv_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

fn bv_texel(fr: BvFrame, bone: i32, k: i32) -> vec4<f32> {
    let a = bv_fetch(fr.row_a, bone, k);
    if (!BV_INTERPOLATE) {
        return a;
    }
    return mix(a, bv_fetch(fr.row_b, bone, k), fr.u);
}

// Texel k of the four influences' bones, blended between the two frames: column i is influence i's
// (`none` past BV_INFLUENCES, where the weight is 0).
fn bv_texels(fr: BvFrame, bones: vec4<i32>, k: i32, none: vec4<f32>) -> mat4x4<f32> {
    var m = mat4x4<f32>(none, none, none, none);
    for (var i = 0; i < BV_INFLUENCES; i++) {
        m[i] = bv_texel(fr, bones[i], k);
    }
    return m;
}

const BV_ZERO = vec4<f32>(0.0, 0.0, 0.0, 0.0);
const BV_UNIT = vec4<f32>(0.0, 0.0, 0.0, 1.0);

// The four influences are skinned together: column i of each matrix below is influence i's texel,
// and a sum over the influences weighted by a vec4 is one matrix-vector product.
//#if lbs
// Linear blend skinning, as bonevat.decode.skin_lbs. Bone i moves a point x to
// s R (x - p) + p + m (m: motion D(p) - p, s: uniform scale; q4, m4 and p4 hold q, (m, s), (p, 0)),
// and its rotation, from the quaternion q = (v, q.w) as blended (not normalised), is
//   R l = l + k (q.w t + v × t),  t = v × l,  k = 2 / |q|²,
// so that, with Σ w = 1, the point is x + Σ (g - w) l + Σ g k (q.w t + v × t) + Σ w m (g = w s,
// l = x - p): weighted sums over the influences of per-influence vectors, one product each.
fn bv_lbs_k(q4: mat4x4<f32>) -> vec4<f32> {
    return 2.0 / vec4<f32>(dot(q4[0], q4[0]), dot(q4[1], q4[1]), dot(q4[2], q4[2]), dot(q4[3], q4[3]));
}

// The rotations' vector parts v_i = q_i.xyz, column i influence i's.
fn bv_lbs_v(q4: mat4x4<f32>) -> mat4x3<f32> {
    return mat4x3<f32>(q4[0].xyz, q4[1].xyz, q4[2].xyz, q4[3].xyz);
}

// Σ_i w_i (s_i R_i (x - p_i) + p_i + m_i), as above.
fn bv_lbs_point(q4: mat4x4<f32>, m4: mat4x4<f32>, p4: mat4x4<f32>, k: vec4<f32>, w: vec4<f32>,
                x: vec3<f32>) -> vec3<f32> {
    let v = bv_lbs_v(q4);
    let l = mat4x3<f32>(x - p4[0].xyz, x - p4[1].xyz, x - p4[2].xyz, x - p4[3].xyz);
    let t = mat4x3<f32>(cross(v[0], l[0]), cross(v[1], l[1]), cross(v[2], l[2]), cross(v[3], l[3]));
    let vt = mat4x3<f32>(cross(v[0], t[0]), cross(v[1], t[1]), cross(v[2], t[2]), cross(v[3], t[3]));
    let g = w * (BV_UNIT * m4);  // w_i s_i
    let gk = g * k;
    let b = gk * (BV_UNIT * q4);  // g_i k_i q_i.w
    return x + l * (g - w) + t * b + vt * gk + (m4 * w).xyz;
}

// Σ_i w_i R_i d for a direction d: R d = c d + k q.w (v × d) + k v (v · d), c = k q.w² - 1, so
// Σ w R d = c d + a × d + Σ w k v (v · d) with c = Σ w c_i and a = Σ w k q.w v.
fn bv_lbs_direction(v: mat4x3<f32>, wk: vec4<f32>, c: f32, a: vec3<f32>, d: vec3<f32>) -> vec3<f32> {
    return c * d + cross(a, d) + v * (wk * (d * v));
}

fn bv_lbs(q4: mat4x4<f32>, m4: mat4x4<f32>, p4: mat4x4<f32>, w: vec4<f32>, position: vec3<f32>,
          normal: vec3<f32>, tangent: vec3<f32>) -> BvSkinned {
    if (BV_INFLUENCES == 1) {
        let q = q4[0] * inverseSqrt(dot(q4[0], q4[0]));  // one influence, weight 1: its bone alone
        return BvSkinned(m4[0].w * bv_rotate(q, position - p4[0].xyz) + p4[0].xyz + m4[0].xyz,
                         normalize(bv_rotate(q, normal)), normalize(bv_rotate(q, tangent)));
    }
    let k = bv_lbs_k(q4);
    let qw = BV_UNIT * q4;  // q_i.w
    let v = bv_lbs_v(q4);
    let wk = w * k;
    let b = wk * qw;
    let c = dot(b, qw) - 1.0;  // Σ w (k q.w² - 1), Σ w = 1
    let a = v * b;
    return BvSkinned(bv_lbs_point(q4, m4, p4, k, w, position), normalize(bv_lbs_direction(v, wk, c, a, normal)),
                     normalize(bv_lbs_direction(v, wk, c, a, tangent)));
}
//#endif
//#if matrix
// Bone i moves x to A (x - p) + p + t, [A | t] its stored rows (columns of r0, r1, r2: row 0, 1, 2 of
// each influence). The rows blended over the influences skin the directions, and x - p_i is
// split into x, shared, and p_i, per influence.
fn bv_matrix_point(r0: mat4x4<f32>, r1: mat4x4<f32>, r2: mat4x4<f32>, p4: mat4x4<f32>, w: vec4<f32>,
                   x: vec3<f32>) -> vec3<f32> {
    let blend = mat4x4<f32>(r0 * w, r1 * w, r2 * w, BV_ZERO);
    var ap = mat4x4<f32>(BV_ZERO, BV_ZERO, BV_ZERO, BV_ZERO);  // column i: A_i p_i - p_i
    for (var i = 0; i < BV_INFLUENCES; i++) {
        ap[i] = p4[i] * mat4x4<f32>(r0[i], r1[i], r2[i], BV_ZERO) - p4[i];
    }
    return (vec4<f32>(x, 1.0) * blend - ap * w).xyz;
}

fn bv_matrix(r0: mat4x4<f32>, r1: mat4x4<f32>, r2: mat4x4<f32>, p4: mat4x4<f32>, w: vec4<f32>,
             position: vec3<f32>, normal: vec3<f32>, tangent: vec3<f32>) -> BvSkinned {
    let blend = mat4x4<f32>(r0 * w, r1 * w, r2 * w, BV_ZERO);
    return BvSkinned(bv_matrix_point(r0, r1, r2, p4, w, position),
                     normalize((vec4<f32>(normal, 0.0) * blend).xyz), normalize((vec4<f32>(tangent, 0.0) * blend).xyz));
}
//#endif
//#if dqs
struct BvDual {
    real: vec4<f32>,
    dual: vec4<f32>,
}

// Dual quaternion skinning: the real (r4) and dual (d4) parts blended with the weights, each
// influence's sign flipped where its real part is antipodal to the first's; normalised by the real
// norm.
fn bv_dqs_blend(r4: mat4x4<f32>, d4: mat4x4<f32>, w: vec4<f32>) -> BvDual {
    let sw = select(w, -w, r4[0] * r4 < vec4<f32>(0.0));  // antipodality fix vs the first
    let br = r4 * sw;
    let inv = inverseSqrt(dot(br, br));
    return BvDual(br * inv, (d4 * sw) * inv);
}

fn bv_dqs_point(dq: BvDual, position: vec3<f32>) -> vec3<f32> {
    let br = dq.real;
    let bd = dq.dual;
    return bv_rotate(br, position) + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
}

fn bv_dqs(dq: BvDual, position: vec3<f32>, normal: vec3<f32>, tangent: vec3<f32>) -> BvSkinned {
    return BvSkinned(bv_dqs_point(dq, position), normalize(bv_rotate(dq.real, normal)),
                     normalize(bv_rotate(dq.real, tangent)));
}
//#endif

// Skin one vertex at clip-local time t. Normal and tangent (xyz) are rotated, not translated.
fn bv_skin(position: vec3<f32>, normal: vec3<f32>, tangent: vec3<f32>, color: vec4<f32>,
           uv1: vec2<f32>, uv2: vec2<f32>, clip: i32, t: f32, do_loop: bool) -> BvSkinned {
    let bones = bv_bones_of(color, uv1, uv2);
    let weights = bv_weights_of(color, uv1);
    let fr = bv_frame(clip, t, do_loop);
//#if lbs
    let m4 = bv_texels(fr, bones, 0, BV_ZERO);  // D(pivot) - pivot, uniform scale
    let q4 = bv_texels(fr, bones, 1, BV_UNIT);
    return bv_lbs(q4, m4, bv_pivots(bones), weights, position, normal, tangent);
//#endif
//#if matrix
    let r0 = bv_texels(fr, bones, 0, BV_ZERO);
    let r1 = bv_texels(fr, bones, 1, BV_ZERO);
    let r2 = bv_texels(fr, bones, 2, BV_ZERO);
    return bv_matrix(r0, r1, r2, bv_pivots(bones), weights, position, normal, tangent);
//#endif
//#if dqs
    let dq = bv_dqs_blend(bv_texels(fr, bones, 0, BV_UNIT), bv_texels(fr, bones, 1, BV_ZERO), weights);
    return bv_dqs(dq, position, normal, tangent);
//#endif
}

// --- crossfade ---
// Cross-fade between two clips: pose A (clip_a at t_a) and pose B (clip_b at t_b) are blended per
// bone with weight w (0: A, 1: B) before skinning, as bonevat.decode.pose_blend does.
// lbs: nlerp of the quaternions, B's sign-aligned to A's (the short arc), lerp of motion and scale.
// dqs: B's dual quaternion sign-aligned by its real part, then both parts lerp.
// matrix: the 3x4 rows lerp; the blended matrix is not rigid (see docs/shaders.md, "Cross-fades").
fn bv_pose_mix(a: mat4x4<f32>, b: mat4x4<f32>, w: f32) -> mat4x4<f32> {
    return mat4x4<f32>(mix(a[0], b[0], w), mix(a[1], b[1], w), mix(a[2], b[2], w), mix(a[3], b[3], w));
}

// B's columns negated where their dot product with A's (of `sa`, `sb`) is negative: the short arc.
fn bv_short_arc(sa: mat4x4<f32>, sb: mat4x4<f32>, b: mat4x4<f32>) -> mat4x4<f32> {
    let d = vec4<f32>(dot(sa[0], sb[0]), dot(sa[1], sb[1]), dot(sa[2], sb[2]), dot(sa[3], sb[3]));
    let s = select(vec4<f32>(1.0), vec4<f32>(-1.0), d < vec4<f32>(0.0));
    return mat4x4<f32>(s.x * b[0], s.y * b[1], s.z * b[2], s.w * b[3]);
}

fn bv_skin_blend(position: vec3<f32>, normal: vec3<f32>, tangent: vec3<f32>, color: vec4<f32>,
                 uv1: vec2<f32>, uv2: vec2<f32>, clip_a: i32, t_a: f32, clip_b: i32, t_b: f32, w: f32,
                 do_loop: bool) -> BvSkinned {
    let bones = bv_bones_of(color, uv1, uv2);
    let weights = bv_weights_of(color, uv1);
    let fa = bv_frame(clip_a, t_a, do_loop);
    let fb = bv_frame(clip_b, t_b, do_loop);
//#if lbs
    let m4 = bv_pose_mix(bv_texels(fa, bones, 0, BV_ZERO), bv_texels(fb, bones, 0, BV_ZERO), w);  // D(p) - p, s
    let qa = bv_texels(fa, bones, 1, BV_UNIT);
    let qb = bv_texels(fb, bones, 1, BV_UNIT);
    return bv_lbs(bv_pose_mix(qa, bv_short_arc(qa, qb, qb), w), m4, bv_pivots(bones), weights, position, normal,
                  tangent);
//#endif
//#if matrix
    let r0 = bv_pose_mix(bv_texels(fa, bones, 0, BV_ZERO), bv_texels(fb, bones, 0, BV_ZERO), w);
    let r1 = bv_pose_mix(bv_texels(fa, bones, 1, BV_ZERO), bv_texels(fb, bones, 1, BV_ZERO), w);
    let r2 = bv_pose_mix(bv_texels(fa, bones, 2, BV_ZERO), bv_texels(fb, bones, 2, BV_ZERO), w);
    return bv_matrix(r0, r1, r2, bv_pivots(bones), weights, position, normal, tangent);
//#endif
//#if dqs
    let ra = bv_texels(fa, bones, 0, BV_UNIT);
    let rb = bv_texels(fb, bones, 0, BV_UNIT);
    let da = bv_texels(fa, bones, 1, BV_ZERO);
    let db = bv_texels(fb, bones, 1, BV_ZERO);
    let dq = bv_dqs_blend(bv_pose_mix(ra, bv_short_arc(ra, rb, rb), w), bv_pose_mix(da, bv_short_arc(ra, rb, db), w),
                          weights);
    return bv_dqs(dq, position, normal, tangent);
//#endif
}

// --- rootmotion ---
//#if root-extract
// Root motion (bake --root-motion extract): the bones hold the character in place; the clip's travel
// on the ground is a curve the engine moves the instance by (docs/shaders.md, "Root motion").
const BV_ROOT_SLOT: i32 = @ROOT_SLOT@;
const BV_ROOT_DX = array<f32, @CLIPS@>(@ROOT_DX@);
const BV_ROOT_DZ = array<f32, @CLIPS@>(@ROOT_DZ@);
const BV_ROOT_DYAW = array<f32, @CLIPS@>(@ROOT_DYAW@);

// Root motion of a clip at clip-local time t within the current loop: (x, z, yaw). Apply it as
// p' = Ry(yaw) p + (x, 0, z) in model space (yaw in radians about +Y). Looping, a loop ends at the
// clip's displacement per loop: compose floor(t / period) of those before it (docs/shaders.md).
fn bv_root_motion(clip: i32, t: f32, do_loop: bool) -> vec3<f32> {
    let fr = bv_frame(clip, t, do_loop);
    let span = BV_RATE[clip] * BV_PERIOD[clip];
    var f = f32(fr.row_a - BV_FIRST_ROW[clip]);
    if (BV_INTERPOLATE) {
        f += fr.u;
    }
    var phase = 0.0;
    if (BV_FRAMES[clip] > 1 && span > 0.0) {
        phase = f / span;
    }
    let e = bv_texel(fr, BV_ROOT_SLOT, 0).xyz;
    return e + phase * vec3<f32>(BV_ROOT_DX[clip], BV_ROOT_DZ[clip], BV_ROOT_DYAW[clip]);
}
//#endif

// --- motionvectors ---
// Motion vectors (TAA, TSR, motion blur): the vertex skinned at t and at the previous frame's time
// t - dt, in one call. The influences and the pivots are read once; when both times fall in the
// same frame interval (the same rows: dt uniform, so every vertex takes the same branch) one pair
// of fetches serves both times with their two blend fractions, else the previous rows are fetched.

struct BvSkinnedMotion {
    position: vec3<f32>,
    previous_position: vec3<f32>,
    normal: vec3<f32>,
    tangent: vec3<f32>,
}

struct BvTexelMotion {
    now: vec4<f32>,
    prev: vec4<f32>,
}

// One texel of a bone at both times: frame fr now, frame pf before.
fn bv_texel_motion(fr: BvFrame, pf: BvFrame, bone: i32, k: i32) -> BvTexelMotion {
    let a = bv_fetch(fr.row_a, bone, k);
    var pa = a;
    if (pf.row_a != fr.row_a) {
        pa = bv_fetch(pf.row_a, bone, k);
    }
    if (!BV_INTERPOLATE) {
        return BvTexelMotion(a, pa);
    }
    let b = bv_fetch(fr.row_b, bone, k);
    var pb = b;
    if (pf.row_a != fr.row_a) {
        pb = bv_fetch(pf.row_b, bone, k);
    }
    return BvTexelMotion(mix(a, b, fr.u), mix(pa, pb, pf.u));
}

struct BvTexelsMotion {
    now: mat4x4<f32>,
    prev: mat4x4<f32>,
}

// bv_texels at both times.
fn bv_texels_motion(fr: BvFrame, pf: BvFrame, bones: vec4<i32>, k: i32, none: vec4<f32>) -> BvTexelsMotion {
    var now = mat4x4<f32>(none, none, none, none);
    var prev = now;
    for (var i = 0; i < BV_INFLUENCES; i++) {
        let m = bv_texel_motion(fr, pf, bones[i], k);
        now[i] = m.now;
        prev[i] = m.prev;
    }
    return BvTexelsMotion(now, prev);
}

// bv_skin at clip-local time t, plus the position at t - dt (the previous frame's clip time).
fn bv_skin_motion(position: vec3<f32>, normal: vec3<f32>, tangent: vec3<f32>, color: vec4<f32>,
                  uv1: vec2<f32>, uv2: vec2<f32>, clip: i32, t: f32, dt: f32, do_loop: bool) -> BvSkinnedMotion {
    let bones = bv_bones_of(color, uv1, uv2);
    let weights = bv_weights_of(color, uv1);
    let fr = bv_frame(clip, t, do_loop);
    let pf = bv_frame(clip, t - dt, do_loop);
//#if lbs
    let m4 = bv_texels_motion(fr, pf, bones, 0, BV_ZERO);
    let q4 = bv_texels_motion(fr, pf, bones, 1, BV_UNIT);
    let p4 = bv_pivots(bones);
    let s = bv_lbs(q4.now, m4.now, p4, weights, position, normal, tangent);
    let pp = bv_lbs_point(q4.prev, m4.prev, p4, bv_lbs_k(q4.prev), weights, position);
//#endif
//#if matrix
    let r0 = bv_texels_motion(fr, pf, bones, 0, BV_ZERO);
    let r1 = bv_texels_motion(fr, pf, bones, 1, BV_ZERO);
    let r2 = bv_texels_motion(fr, pf, bones, 2, BV_ZERO);
    let p4 = bv_pivots(bones);
    let s = bv_matrix(r0.now, r1.now, r2.now, p4, weights, position, normal, tangent);
    let pp = bv_matrix_point(r0.prev, r1.prev, r2.prev, p4, weights, position);
//#endif
//#if dqs
    let r4 = bv_texels_motion(fr, pf, bones, 0, BV_UNIT);
    let d4 = bv_texels_motion(fr, pf, bones, 1, BV_ZERO);
    let s = bv_dqs(bv_dqs_blend(r4.now, d4.now, weights), position, normal, tangent);
    let pp = bv_dqs_point(bv_dqs_blend(r4.prev, d4.prev, weights), position);
//#endif
    return BvSkinnedMotion(s.position, pp, s.normal, s.tangent);
}

// --- sockets ---
//#if sockets
// Sockets: a bone's animated transform, for a prop drawn beside the crowd that follows a hand.
// BV_BIND: each bone's bind matrix [L | o] (bone → mesh space at rest, bonevat.json bones[i].bind),
// its columns L0, L1, L2 and (o, 1); bv_bind(bone) returns it. A host that holds the table in a
// buffer or a texture instead (a table of many bones as a constant compiles slowly on some
// drivers) asks for the library without it (bonevat.shaders.specialize(..., bind_table=False)) and
// declares its own bv_bind.
//#endif
//#if sockets-table
const BV_BIND = array<mat4x4<f32>, @BONES@>(@BINDS@);

fn bv_bind(bone: i32) -> mat4x4<f32> {
    var binds = BV_BIND;  // one copy of the table, indexed once
    return binds[bone];
}
//#endif
//#if sockets

// Bone `bone`'s transform at clip-local time t, bone space → model space: G = D · bind, D the
// transform the bone skins with (frames found and blended as bv_skin does), as
// bonevat.decode.bone_transform computes it. A prop vertex x authored in the bone's space is drawn
// at (G * vec4(x, 1.0)).xyz; with the prop's offset O (bone space), at G * O * vec4(x, 1.0).
fn bv_bone_transform(bone: i32, clip: i32, t: f32, do_loop: bool) -> mat4x4<f32> {
    let fr = bv_frame(clip, t, do_loop);
    let b = bv_bind(bone);
//#endif
//#if sockets-lbs
    // D x = s R (x - p) + p + m: G's columns s R L_j, its origin p + m + s R (o - p)
    let m = bv_texel(fr, bone, 0);
    let q = normalize(bv_texel(fr, bone, 1));
    let p = BV_PIVOT[bone].xyz;
    return mat4x4<f32>(vec4<f32>(m.w * bv_rotate(q, b[0].xyz), 0.0), vec4<f32>(m.w * bv_rotate(q, b[1].xyz), 0.0),
                       vec4<f32>(m.w * bv_rotate(q, b[2].xyz), 0.0),
                       vec4<f32>(p + m.xyz + m.w * bv_rotate(q, b[3].xyz - p), 1.0));
//#endif
//#if sockets-matrix
    // D x = A (x - p) + p + m, the rows [A | m] stored: G's columns A L_j, its origin p + m + A (o - p)
    let rows = mat4x4<f32>(bv_texel(fr, bone, 0), bv_texel(fr, bone, 1), bv_texel(fr, bone, 2),
                           vec4<f32>(0.0, 0.0, 0.0, 1.0));
    let p = BV_PIVOT[bone].xyz;
    var g = transpose(rows) * mat4x4<f32>(b[0], b[1], b[2], vec4<f32>(b[3].xyz - p, 1.0));
    g[3] = vec4<f32>(g[3].xyz + p, 1.0);
    return g;
//#endif
//#if sockets-dqs
    // the dual quaternion normalised by its real part's norm: G's columns R L_j, its origin D(o)
    let r = bv_texel(fr, bone, 0);
    let inv = inverseSqrt(dot(r, r));
    let dq = BvDual(r * inv, bv_texel(fr, bone, 1) * inv);
    return mat4x4<f32>(vec4<f32>(bv_rotate(dq.real, b[0].xyz), 0.0), vec4<f32>(bv_rotate(dq.real, b[1].xyz), 0.0),
                       vec4<f32>(bv_rotate(dq.real, b[2].xyz), 0.0), vec4<f32>(bv_dqs_point(dq, b[3].xyz), 1.0));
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
const BV_JOINTS: i32 = @JOINTS@;
const BV_POSE_STRIDE: i32 = @JOINTS@ * @TEXELS_PER_BONE@;  // texels of one pose row
//#endif
//#if joint-draw
// The host declares the pose rows, written by bv_pose_pass (a storage buffer, row after row):
//   @group(0) @binding(N) var<storage, read> bv_pose: array<vec4<f32>>;
fn bv_pose_texels(slot: i32, bones: vec4<i32>, k: i32, none: vec4<f32>) -> mat4x4<f32> {
    var m = mat4x4<f32>(none, none, none, none);
    for (var i = 0; i < BV_INFLUENCES; i++) {
        m[i] = bv_pose[slot * BV_POSE_STRIDE + bones[i] * BV_TEXELS_PER_BONE + k];
    }
    return m;
}

// Skin one vertex of a fading instance with its slot's pose row: bv_skin after the fetch, one texel
// per influence and texel (no frame interpolation: the pass did it).
fn bv_skin_pose(position: vec3<f32>, normal: vec3<f32>, tangent: vec3<f32>, color: vec4<f32>,
                uv1: vec2<f32>, uv2: vec2<f32>, slot: i32) -> BvSkinned {
    let bones = bv_bones_of(color, uv1, uv2);
    let weights = bv_weights_of(color, uv1);
//#endif
//#if joint-draw-lbs
    let m4 = bv_pose_texels(slot, bones, 0, BV_ZERO);
    let q4 = bv_pose_texels(slot, bones, 1, BV_UNIT);
    return bv_lbs(q4, m4, bv_pivots(bones), weights, position, normal, tangent);
//#endif
//#if joint-draw-matrix
    let r0 = bv_pose_texels(slot, bones, 0, BV_ZERO);
    let r1 = bv_pose_texels(slot, bones, 1, BV_ZERO);
    let r2 = bv_pose_texels(slot, bones, 2, BV_ZERO);
    return bv_matrix(r0, r1, r2, bv_pivots(bones), weights, position, normal, tangent);
//#endif
//#if joint-draw-dqs
    let dq = bv_dqs_blend(bv_pose_texels(slot, bones, 0, BV_UNIT), bv_pose_texels(slot, bones, 1, BV_ZERO), weights);
    return bv_dqs(dq, position, normal, tangent);
//#endif
//#if joint-draw
}
//#endif
//#if joint-pass
// The pose pass, as bonevat.decode.joint_pose_blend: one invocation per (slot, bone). Bindings:
//   1 bv_bones      the bone texture
//   2 bv_skeleton   the skeleton table, BV_JOINTS texels per row: row 0 (parent, depth, 0, 0),
//                   rows 1-3 bind's rows, rows 4-6 bind⁻¹'s rows (bonevat.decode.skeleton_table)
//   3 bv_fades      two texels per slot: (clip_a, t_a, clip_b, t_b), (w, loop, 0, 0)
//   4 bv_pose_out   the pose rows written (BV_POSE_STRIDE texels per slot)
// Dispatch ceil(slots * BV_JOINTS / 64) workgroups.
@group(0) @binding(1) var bv_bones: texture_2d<f32>;
@group(0) @binding(2) var<storage, read> bv_skeleton: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bv_fades: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> bv_pose_out: array<vec4<f32>>;

// Row r of the skeleton table at bone b.
fn bv_skeleton_row(r: i32, b: i32) -> vec4<f32> {
    return bv_skeleton[r * BV_JOINTS + b];
}

// An affine transform (last row 0 0 0 1) from its three rows.
fn bv_affine_rows(r0: vec4<f32>, r1: vec4<f32>, r2: vec4<f32>) -> mat4x4<f32> {
    return transpose(mat4x4<f32>(r0, r1, r2, vec4<f32>(0.0, 0.0, 0.0, 1.0)));
}

// R(q / |q|) of a quaternion of any length.
fn bv_rotation(q: vec4<f32>) -> mat3x3<f32> {
    let k = 2.0 / dot(q, q);
    let x = q.x; let y = q.y; let z = q.z; let w = q.w;
    return mat3x3<f32>(
        vec3<f32>(1.0 - k * (y * y + z * z), k * (x * y + w * z), k * (x * z - w * y)),
        vec3<f32>(k * (x * y - w * z), 1.0 - k * (x * x + z * z), k * (y * z + w * x)),
        vec3<f32>(k * (x * z + w * y), k * (y * z - w * x), 1.0 - k * (x * x + y * y)));
}

fn bv_affine(a: mat3x3<f32>, c: vec3<f32>) -> mat4x4<f32> {
    return mat4x4<f32>(vec4<f32>(a[0], 0.0), vec4<f32>(a[1], 0.0), vec4<f32>(a[2], 0.0), vec4<f32>(c, 1.0));
}

fn bv_linear(m: mat4x4<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(m[0].xyz, m[1].xyz, m[2].xyz);
}

// The inverse of an affine transform: the linear part's by its cofactors.
fn bv_affine_inverse(m: mat4x4<f32>) -> mat4x4<f32> {
    let c0 = m[0].xyz; let c1 = m[1].xyz; let c2 = m[2].xyz;
    let r0 = cross(c1, c2); let r1 = cross(c2, c0); let r2 = cross(c0, c1);
    let inv = 1.0 / dot(c0, r0);
    let a = transpose(mat3x3<f32>(r0 * inv, r1 * inv, r2 * inv));
    return bv_affine(a, -(a * m[3].xyz));
}

// The unit quaternion of a rotation matrix (Shepperd: the largest component first).
fn bv_quat_of(r: mat3x3<f32>) -> vec4<f32> {
    let m00 = r[0].x; let m11 = r[1].y; let m22 = r[2].z;
    let m01 = r[1].x; let m10 = r[0].y; let m02 = r[2].x; let m20 = r[0].z; let m12 = r[2].y; let m21 = r[1].z;
    let tr = m00 + m11 + m22;
    var q: vec4<f32>;
    if (tr > 0.0) {
        let s = sqrt(max(1.0 + tr, 0.0));
        q = vec4<f32>((m21 - m12) * 0.5 / s, (m02 - m20) * 0.5 / s, (m10 - m01) * 0.5 / s, 0.5 * s);
    } else if (m00 >= m11 && m00 >= m22) {
        let s = sqrt(max(1.0 + m00 - m11 - m22, 0.0));
        q = vec4<f32>(0.5 * s, (m01 + m10) * 0.5 / s, (m02 + m20) * 0.5 / s, (m21 - m12) * 0.5 / s);
    } else if (m11 >= m22) {
        let s = sqrt(max(1.0 + m11 - m00 - m22, 0.0));
        q = vec4<f32>((m01 + m10) * 0.5 / s, 0.5 * s, (m12 + m21) * 0.5 / s, (m02 - m20) * 0.5 / s);
    } else {
        let s = sqrt(max(1.0 + m22 - m00 - m11, 0.0));
        q = vec4<f32>((m02 + m20) * 0.5 / s, (m12 + m21) * 0.5 / s, 0.5 * s, (m10 - m01) * 0.5 / s);
    }
    return normalize(q);
}

// Slerp on the short arc; the angle from atan2 (accurate where acos is not), a lerp where it vanishes.
fn bv_slerp(a: vec4<f32>, b_in: vec4<f32>, w: f32) -> vec4<f32> {
    let b = select(b_in, -b_in, dot(a, b_in) < 0.0);
    let angle = 2.0 * atan2(length(a - b), length(a + b));
    let s = sin(angle);
    var ka = 1.0 - w;
    var kb = w;
    if (s >= 1e-6) {
        ka = sin((1.0 - w) * angle) / s;
        kb = sin(w * angle) / s;
    }
    return normalize(ka * a + kb * b);
}

struct BvSplit {
    q: vec4<f32>,
    s: mat3x3<f32>,
}

// A linear part as R(q) · S: q of its column-normalised matrix, S = R(q)ᵀ M.
fn bv_split(m: mat3x3<f32>) -> BvSplit {
    let q = bv_quat_of(mat3x3<f32>(normalize(m[0]), normalize(m[1]), normalize(m[2])));
    return BvSplit(q, transpose(bv_rotation(q)) * m);
}

// The joint-space blend of two parent-relative transforms.
fn bv_blend_local(la: mat4x4<f32>, lb: mat4x4<f32>, w: f32) -> mat4x4<f32> {
    let sa = bv_split(bv_linear(la));
    let sb = bv_split(bv_linear(lb));
    let s = mat3x3<f32>(mix(sa.s[0], sb.s[0], w), mix(sa.s[1], sb.s[1], w), mix(sa.s[2], sb.s[2], w));
    return bv_affine(bv_rotation(bv_slerp(sa.q, sb.q, w)) * s, mix(la[3].xyz, lb[3].xyz, w));
}

// Bone b's world G = D · bind at frame fr, D read as one influence of weight 1 reads it (the pivot
// from the texture's pivot row: one fetch, where indexing the constant table may copy it).
fn bv_pose_world(fr: BvFrame, b: i32) -> mat4x4<f32> {
    let bind = bv_affine_rows(bv_skeleton_row(1, b), bv_skeleton_row(2, b), bv_skeleton_row(3, b));
//#endif
//#if joint-pass-lbs
    let m = bv_texel(fr, b, 0);
    let a = bv_rotation(bv_texel(fr, b, 1)) * m.w;
    let p = bv_fetch(BV_PIVOT_ROW, b, 0).xyz;
    let d = bv_affine(a, p + m.xyz - a * p);
//#endif
//#if joint-pass-matrix
    let d0 = bv_texel(fr, b, 0);
    let d1 = bv_texel(fr, b, 1);
    let d2 = bv_texel(fr, b, 2);
    let a = transpose(mat3x3<f32>(d0.xyz, d1.xyz, d2.xyz));
    let p = bv_fetch(BV_PIVOT_ROW, b, 0).xyz;
    let d = bv_affine(a, p + vec3<f32>(d0.w, d1.w, d2.w) - a * p);
//#endif
//#if joint-pass-dqs
    let r = bv_texel(fr, b, 0);
    let inv = inverseSqrt(dot(r, r));
    let dq = BvDual(r * inv, bv_texel(fr, b, 1) * inv);
    let d = bv_affine(bv_rotation(dq.real), bv_dqs_point(dq, vec3<f32>(0.0)));
//#endif
//#if joint-pass
    return d * bind;
}

// The texels of bone b in a fade's pose: the locals of b and its ancestors blended, composed, and
// D = G · bind⁻¹ in the bake's encoding, as bonevat.decode.joint_texels writes it.
fn bv_pose_bone(fa: BvFrame, fb: BvFrame, w: f32, bone: i32) -> mat4x4<f32> {
    var ga = bv_pose_world(fa, bone);
    var gb = bv_pose_world(fb, bone);
    var g = mat4x4<f32>(vec4<f32>(1.0, 0.0, 0.0, 0.0), vec4<f32>(0.0, 1.0, 0.0, 0.0), vec4<f32>(0.0, 0.0, 1.0, 0.0),
                        vec4<f32>(0.0, 0.0, 0.0, 1.0));
    var j = bone;
    for (var step = 0; step <= BV_JOINTS; step++) {  // bounded: a bone has fewer ancestors than bones
        let parent = i32(bv_skeleton_row(0, j).x);
        if (parent < 0) {
            g = bv_blend_local(ga, gb, w) * g;
            break;
        }
        let pa = bv_pose_world(fa, parent);
        let pb = bv_pose_world(fb, parent);
        g = bv_blend_local(bv_affine_inverse(pa) * ga, bv_affine_inverse(pb) * gb, w) * g;
        ga = pa;
        gb = pb;
        j = parent;
    }
    let d = g * bv_affine_rows(bv_skeleton_row(4, bone), bv_skeleton_row(5, bone), bv_skeleton_row(6, bone));
    let a = bv_linear(d);
//#endif
//#if joint-pass-matrix
    let p = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
    let moved = a * p + d[3].xyz - p;
    let rows = transpose(d);
    return mat4x4<f32>(vec4<f32>(rows[0].xyz, moved.x), vec4<f32>(rows[1].xyz, moved.y),
                       vec4<f32>(rows[2].xyz, moved.z), BV_ZERO);
//#endif
//#if joint-pass-lbs
    let s = sqrt((dot(a[0], a[0]) + dot(a[1], a[1]) + dot(a[2], a[2])) / 3.0);
    var q = bv_quat_of(a * (1.0 / s));
    q = select(q, -q, q.w < 0.0);
    let p = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
    return mat4x4<f32>(vec4<f32>(a * p + d[3].xyz - p, s), q, BV_ZERO, BV_ZERO);
//#endif
//#if joint-pass-dqs
    let s = sqrt((dot(a[0], a[0]) + dot(a[1], a[1]) + dot(a[2], a[2])) / 3.0);
    var q = bv_quat_of(a * (1.0 / s));
    q = select(q, -q, q.w < 0.0);
    let t = 0.5 * d[3].xyz;  // the dual part ½ (t, 0) ⊗ q
    return mat4x4<f32>(q, vec4<f32>(q.w * t + cross(t, q.xyz), -dot(t, q.xyz)), BV_ZERO, BV_ZERO);
//#endif
//#if joint-pass
}

@compute @workgroup_size(64)
fn bv_pose_pass(@builtin(global_invocation_id) gid: vec3<u32>) {
    let slot = i32(gid.x) / BV_JOINTS;
    let bone = i32(gid.x) % BV_JOINTS;
    if (slot >= i32(arrayLength(&bv_fades)) / 2) {
        return;
    }
    let f0 = bv_fades[2 * slot];
    let f1 = bv_fades[2 * slot + 1];
    let do_loop = f1.y > 0.5;
    let texels = bv_pose_bone(bv_frame(i32(f0.x), f0.y, do_loop), bv_frame(i32(f0.z), f0.w, do_loop), f1.x, bone);
    for (var k = 0; k < BV_TEXELS_PER_BONE; k++) {
        bv_pose_out[slot * BV_POSE_STRIDE + bone * BV_TEXELS_PER_BONE + k] = texels[k];
    }
}
//#endif
