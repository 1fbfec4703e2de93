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

fn bv_fetch(row: i32, bone: i32, k: i32) -> vec4<f32> {
    @ADDRESS@
    return textureLoad(bv_bones, bv_row_origin(vec2<i32>(x, y)), 0);
}

// Clip-local time t (seconds) → texture rows of the two frames around it and the blend fraction.
fn bv_frame(clip: i32, t: f32, do_loop: bool) -> BvFrame {
    let first = BV_FIRST_ROW[clip];
    let last = BV_FRAMES[clip] - 1;
    let period = BV_PERIOD[clip];
    if (last < 1 || period <= 0.0) {
        return BvFrame(first, first, 0.0);
    }
    var local = clamp(t, 0.0, BV_DURATION[clip]);
    if (do_loop) {
        local = t - period * floor(t / period);
    }
    // held at the end: the last frame itself, not duration × rate rounded a hair below it
    let f = select(f32(last), local * BV_RATE[clip], do_loop || t < BV_DURATION[clip]);
    let a = min(i32(floor(f)), last);
    let u = min(f - f32(a), 1.0);
    var b = a + 1;
    if (a >= last) {
        b = select(last, 0, do_loop);
    }
    return BvFrame(first + a, first + b, u);
}

// Per-instance playback: the clip's local time from the scene time, computed on the GPU.
fn bv_clip_time(time: f32, start: f32, speed: f32) -> f32 {
    return (time - start) * speed;
}

fn bv_bones_of(color: vec4<f32>, uv1: vec2<f32>, uv2: vec2<f32>) -> vec4<i32> {
//#if compact7
    let x = i32(uv1.x + 0.5);
    let y = i32(uv1.y + 0.5);
    return vec4<i32>(i32(color.a * 255.0 + 0.5), x & 127, y & 127, ((x >> 7u) << 4u) | (y >> 7u));
//#endif
//#if wide11
    return vec4<i32>(i32(uv1.x + 0.5), i32(uv1.y + 0.5), i32(uv2.x + 0.5), i32(uv2.y + 0.5));
//#endif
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

// Skin one vertex at clip-local time t. Normal and tangent (xyz) are rotated, not translated.
fn bv_skin(position: vec3<f32>, normal: vec3<f32>, tangent: vec3<f32>, color: vec4<f32>,
           uv1: vec2<f32>, uv2: vec2<f32>, clip: i32, t: f32, do_loop: bool) -> BvSkinned {
    let bones = bv_bones_of(color, uv1, uv2);
    var weights = vec4<f32>(color.rgb, 1.0 - (color.r + color.g + color.b));
    if (BV_INFLUENCES < 4) {
        var kept = weights[0];  // influence LOD: renormalise the strongest BV_INFLUENCES
        for (var i = 1; i < BV_INFLUENCES; i++) {
            kept += weights[i];
        }
        weights = weights / kept;
    }
    let fr = bv_frame(clip, t, do_loop);
    var p = vec3<f32>(0.0);
    var n = vec3<f32>(0.0);
    var tg = vec3<f32>(0.0);
//#if lbs
    for (var i = 0; i < BV_INFLUENCES; i++) {
        let bone = bones[i];
        let w = weights[i];
        let motion = bv_texel(fr, bone, 0);  // D(pivot) - pivot, uniform scale
        var q = bv_texel(fr, bone, 1);
        q = q * inverseSqrt(dot(q, q));
        let pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        p += w * (motion.w * bv_rotate(q, position - pivot) + pivot + motion.xyz);
        n += w * bv_rotate(q, normal);
        tg += w * bv_rotate(q, tangent);
    }
//#endif
//#if matrix
    for (var i = 0; i < BV_INFLUENCES; i++) {
        let bone = bones[i];
        let w = weights[i];
        let r0 = bv_texel(fr, bone, 0);
        let r1 = bv_texel(fr, bone, 1);
        let r2 = bv_texel(fr, bone, 2);
        let pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        let l = position - pivot;
        p += w * (vec3<f32>(dot(r0.xyz, l), dot(r1.xyz, l), dot(r2.xyz, l)) + pivot + vec3<f32>(r0.w, r1.w, r2.w));
        n += w * vec3<f32>(dot(r0.xyz, normal), dot(r1.xyz, normal), dot(r2.xyz, normal));
        tg += w * vec3<f32>(dot(r0.xyz, tangent), dot(r1.xyz, tangent), dot(r2.xyz, tangent));
    }
//#endif
//#if dqs
    let real0 = bv_texel(fr, bones[0], 0);
    var br = weights[0] * real0;
    var bd = weights[0] * bv_texel(fr, bones[0], 1);
    for (var i = 1; i < BV_INFLUENCES; i++) {
        let real = bv_texel(fr, bones[i], 0);
        let dual = bv_texel(fr, bones[i], 1);
        let w = select(weights[i], -weights[i], dot(real, real0) < 0.0);  // antipodality fix vs the first
        br += w * real;
        bd += w * dual;
    }
    let inv = inverseSqrt(dot(br, br));
    br = br * inv;
    bd = bd * inv;
    p = bv_rotate(br, position) + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
    n = bv_rotate(br, normal);
    tg = bv_rotate(br, tangent);
//#endif
    return BvSkinned(p, normalize(n), normalize(tg));
}

// --- crossfade ---
// Cross-fade between two clips: pose A (clip_a at t_a) and pose B (clip_b at t_b) are blended per
// bone with weight w (0: A, 1: B) before skinning, as bonevat.decode.pose_blend does.
// lbs: nlerp of the quaternions, B's sign-aligned to A's (the short arc), lerp of motion and scale.
// dqs: B's dual quaternion sign-aligned by its real part, then both parts lerp.
// matrix: the 3x4 rows lerp; the blended matrix is not rigid (see docs/shaders.md, "Cross-fades").
fn bv_pose_mix(fa: BvFrame, fb: BvFrame, w: f32, bone: i32, k: i32) -> vec4<f32> {
    return mix(bv_texel(fa, bone, k), bv_texel(fb, bone, k), w);
}

fn bv_skin_blend(position: vec3<f32>, normal: vec3<f32>, tangent: vec3<f32>, color: vec4<f32>,
                 uv1: vec2<f32>, uv2: vec2<f32>, clip_a: i32, t_a: f32, clip_b: i32, t_b: f32, w: f32,
                 do_loop: bool) -> BvSkinned {
    let bones = bv_bones_of(color, uv1, uv2);
    let weights = vec4<f32>(color.rgb, 1.0 - (color.r + color.g + color.b));
    let fa = bv_frame(clip_a, t_a, do_loop);
    let fb = bv_frame(clip_b, t_b, do_loop);
    var p = vec3<f32>(0.0);
    var n = vec3<f32>(0.0);
    var tg = vec3<f32>(0.0);
//#if lbs
    for (var i = 0; i < 4; i++) {
        let bone = bones[i];
        let wi = weights[i];
        let motion = bv_pose_mix(fa, fb, w, bone, 0);  // D(pivot) - pivot, uniform scale
        let qa = bv_texel(fa, bone, 1);
        var qb = bv_texel(fb, bone, 1);
        qb = select(qb, -qb, dot(qa, qb) < 0.0);  // the short arc
        var q = mix(qa, qb, w);
        q = q * inverseSqrt(dot(q, q));
        let pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        p += wi * (motion.w * bv_rotate(q, position - pivot) + pivot + motion.xyz);
        n += wi * bv_rotate(q, normal);
        tg += wi * bv_rotate(q, tangent);
    }
//#endif
//#if matrix
    for (var i = 0; i < 4; i++) {
        let bone = bones[i];
        let wi = weights[i];
        let r0 = bv_pose_mix(fa, fb, w, bone, 0);
        let r1 = bv_pose_mix(fa, fb, w, bone, 1);
        let r2 = bv_pose_mix(fa, fb, w, bone, 2);
        let pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        let l = position - pivot;
        p += wi * (vec3<f32>(dot(r0.xyz, l), dot(r1.xyz, l), dot(r2.xyz, l)) + pivot + vec3<f32>(r0.w, r1.w, r2.w));
        n += wi * vec3<f32>(dot(r0.xyz, normal), dot(r1.xyz, normal), dot(r2.xyz, normal));
        tg += wi * vec3<f32>(dot(r0.xyz, tangent), dot(r1.xyz, tangent), dot(r2.xyz, tangent));
    }
//#endif
//#if dqs
    var br = vec4<f32>(0.0);
    var bd = vec4<f32>(0.0);
    var real0 = vec4<f32>(0.0);
    for (var i = 0; i < 4; i++) {
        let bone = bones[i];
        let ra = bv_texel(fa, bone, 0);
        let rb = bv_texel(fb, bone, 0);
        let db = bv_texel(fb, bone, 1);
        let flip = dot(ra, rb) < 0.0;  // the short arc: B sign-aligned to A
        let real = mix(ra, select(rb, -rb, flip), w);
        let dual = mix(bv_texel(fa, bone, 1), select(db, -db, flip), w);
        if (i == 0) {
            real0 = real;
        }
        let wi = select(weights[i], -weights[i], dot(real, real0) < 0.0);  // antipodality fix vs the first
        br += wi * real;
        bd += wi * dual;
    }
    let inv = inverseSqrt(dot(br, br));
    br = br * inv;
    bd = bd * inv;
    p = bv_rotate(br, position) + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
    n = bv_rotate(br, normal);
    tg = bv_rotate(br, tangent);
//#endif
    return BvSkinned(p, normalize(n), normalize(tg));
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

// The per-influence point of each mode, as bv_skin computes it.
//#if lbs
fn bv_lbs_point(motion: vec4<f32>, q: vec4<f32>, pivot: vec3<f32>, position: vec3<f32>) -> vec3<f32> {
    return motion.w * bv_rotate(q, position - pivot) + pivot + motion.xyz;
}
//#endif
//#if matrix
fn bv_matrix_point(r0: vec4<f32>, r1: vec4<f32>, r2: vec4<f32>, pivot: vec3<f32>, position: vec3<f32>) -> vec3<f32> {
    let l = position - pivot;
    return vec3<f32>(dot(r0.xyz, l), dot(r1.xyz, l), dot(r2.xyz, l)) + pivot + vec3<f32>(r0.w, r1.w, r2.w);
}
//#endif
//#if dqs
fn bv_dqs_point(br: vec4<f32>, bd: vec4<f32>, position: vec3<f32>) -> vec3<f32> {
    return bv_rotate(br, position) + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
}
//#endif

// bv_skin at clip-local time t, plus the position at t - dt (the previous frame's clip time).
fn bv_skin_motion(position: vec3<f32>, normal: vec3<f32>, tangent: vec3<f32>, color: vec4<f32>,
                  uv1: vec2<f32>, uv2: vec2<f32>, clip: i32, t: f32, dt: f32, do_loop: bool) -> BvSkinnedMotion {
    let bones = bv_bones_of(color, uv1, uv2);
    var weights = vec4<f32>(color.rgb, 1.0 - (color.r + color.g + color.b));
    if (BV_INFLUENCES < 4) {
        var kept = weights[0];  // influence LOD, as bv_skin
        for (var i = 1; i < BV_INFLUENCES; i++) {
            kept += weights[i];
        }
        weights = weights / kept;
    }
    let fr = bv_frame(clip, t, do_loop);
    let pf = bv_frame(clip, t - dt, do_loop);
    var p = vec3<f32>(0.0);
    var pp = vec3<f32>(0.0);
    var n = vec3<f32>(0.0);
    var tg = vec3<f32>(0.0);
//#if lbs
    for (var i = 0; i < BV_INFLUENCES; i++) {
        let bone = bones[i];
        let w = weights[i];
        let motion = bv_texel_motion(fr, pf, bone, 0);
        let qs = bv_texel_motion(fr, pf, bone, 1);
        let q = qs.now * inverseSqrt(dot(qs.now, qs.now));
        let prev_q = qs.prev * inverseSqrt(dot(qs.prev, qs.prev));
        let pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        p += w * bv_lbs_point(motion.now, q, pivot, position);
        pp += w * bv_lbs_point(motion.prev, prev_q, pivot, position);
        n += w * bv_rotate(q, normal);
        tg += w * bv_rotate(q, tangent);
    }
//#endif
//#if matrix
    for (var i = 0; i < BV_INFLUENCES; i++) {
        let bone = bones[i];
        let w = weights[i];
        let r0 = bv_texel_motion(fr, pf, bone, 0);
        let r1 = bv_texel_motion(fr, pf, bone, 1);
        let r2 = bv_texel_motion(fr, pf, bone, 2);
        let pivot = bv_fetch(BV_PIVOT_ROW, bone, 0).xyz;
        p += w * bv_matrix_point(r0.now, r1.now, r2.now, pivot, position);
        pp += w * bv_matrix_point(r0.prev, r1.prev, r2.prev, pivot, position);
        n += w * vec3<f32>(dot(r0.now.xyz, normal), dot(r1.now.xyz, normal), dot(r2.now.xyz, normal));
        tg += w * vec3<f32>(dot(r0.now.xyz, tangent), dot(r1.now.xyz, tangent), dot(r2.now.xyz, tangent));
    }
//#endif
//#if dqs
    let real0 = bv_texel_motion(fr, pf, bones[0], 0);
    let dual0 = bv_texel_motion(fr, pf, bones[0], 1);
    var br = weights[0] * real0.now;
    var bd = weights[0] * dual0.now;
    var pbr = weights[0] * real0.prev;
    var pbd = weights[0] * dual0.prev;
    for (var i = 1; i < BV_INFLUENCES; i++) {
        let real = bv_texel_motion(fr, pf, bones[i], 0);
        let dual = bv_texel_motion(fr, pf, bones[i], 1);
        let w = select(weights[i], -weights[i], dot(real.now, real0.now) < 0.0);  // antipodality fix vs the first
        let pw = select(weights[i], -weights[i], dot(real.prev, real0.prev) < 0.0);
        br += w * real.now;
        bd += w * dual.now;
        pbr += pw * real.prev;
        pbd += pw * dual.prev;
    }
    let inv = inverseSqrt(dot(br, br));
    br = br * inv;
    bd = bd * inv;
    let pinv = inverseSqrt(dot(pbr, pbr));
    pbr = pbr * pinv;
    pbd = pbd * pinv;
    p = bv_dqs_point(br, bd, position);
    pp = bv_dqs_point(pbr, pbd, position);
    n = bv_rotate(br, normal);
    tg = bv_rotate(br, tangent);
//#endif
    return BvSkinnedMotion(p, pp, normalize(n), normalize(tg));
}
