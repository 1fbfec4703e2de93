// bonevat-three's joint-space cross-fade on WebGL2: a pose pass drawn into a float render target.
//
// A fading instance holds a slot: one row of the pose target, `texels per bone` texels per bone
// (2 for lbs and dqs, 3 for matrix), bone b at x = b * texels + k, y = slot. The pass (bv_pose_fragment,
// one fragment per texel) decodes each bone's delta D from the bone texture for both clips, turns
// them into parent-relative transforms with the skeleton table (bones[].parent and bones[].bind from
// bonevat.json), blends those joint by joint (rotation: slerp on the short arc; translation and
// scale: lerp), composes the hierarchy by walking the bone's ancestors and writes the blended delta
// in the bake's own encoding. The instance's vertex shader reads its slot's row instead of the bone
// texture (bv_skin_pose: one fetch per texel per influence, no frame interpolation).
//
// The pass draws only while some slot is taken: a crowd that does not fade pays nothing for it.

import {
  BufferAttribute,
  BufferGeometry,
  DataTexture,
  FloatType,
  GLSL3,
  Mesh,
  NearestFilter,
  NoColorSpace,
  OrthographicCamera,
  RawShaderMaterial,
  RGBAFormat,
  Scene,
  WebGLRenderTarget,
} from "three";

/** Texels per bone of each bone mode, as the bone texture and the pose row store them. */
export const TEXELS_PER_BONE = Object.freeze({ lbs: 2, dqs: 2, matrix: 3 });

/** Rows of the skeleton table: (parent, depth), bind as three 3×4 rows, bind⁻¹ as three rows. */
export const SKELETON_ROWS = 7;

// Texels per slot of the slot table: (clip, start, speed, loop) of the outgoing clip, the same of the
// incoming clip, (fade start, 1 / duration, held weight, 0).
const SLOT_TEXELS = 3;

/**
 * The skeleton of a bake (bonevat.json bones[]), checked for a joint-space fade: parents, depth
 * (edges to the root) and bind matrices (rows, bone → mesh space at rest) with their inverses.
 * Throws one line when the bake stores no bind matrices.
 */
export function jointSkeleton(meta) {
  const bones = meta.bones ?? [];
  const name = meta.name ?? "?";
  if (!bones.length) throw new Error(`bonevat: bake "${name}" has no bones: a joint-space fade needs a bone mode`);
  if (!bones.every((b) => Array.isArray(b.bind) && Number.isInteger(b.parent))) {
    throw new Error(
      `bonevat: bake "${name}" stores no bones[].bind / bones[].parent: bake it again for joint-space fades (or use space: "mesh")`,
    );
  }
  const count = bones.length;
  const parents = bones.map((b) => b.parent);
  const depth = new Array(count).fill(-1);
  const depthOf = (i, seen = 0) => {
    if (depth[i] >= 0) return depth[i];
    if (seen > count) throw new Error(`bonevat: bake "${name}": bones[].parent has a cycle`);
    const p = parents[i];
    if (p >= count) throw new Error(`bonevat: bake "${name}": bone ${i}'s parent ${p} is not a bone`);
    depth[i] = p < 0 ? 0 : depthOf(p, seen + 1) + 1;
    return depth[i];
  };
  for (let i = 0; i < count; i++) depthOf(i);
  const bind = bones.map((b) => b.bind.map((row) => row.slice()));
  const inverseBind = bind.map(invertAffine);
  return { names: bones.map((b) => b.name), parents, depth, bind, inverseBind, maxDepth: Math.max(...depth) };
}

// Inverse of an affine 4×4 given as rows (last row 0 0 0 1), in float64.
function invertAffine(m) {
  const [a, b, c] = [m[0], m[1], m[2]];
  const c00 = b[1] * c[2] - b[2] * c[1];
  const c01 = a[2] * c[1] - a[1] * c[2];
  const c02 = a[1] * b[2] - a[2] * b[1];
  const c10 = b[2] * c[0] - b[0] * c[2];
  const c11 = a[0] * c[2] - a[2] * c[0];
  const c12 = a[2] * b[0] - a[0] * b[2];
  const c20 = b[0] * c[1] - b[1] * c[0];
  const c21 = a[1] * c[0] - a[0] * c[1];
  const c22 = a[0] * b[1] - a[1] * b[0];
  const det = a[0] * c00 + a[1] * c10 + a[2] * c20;
  if (!(Math.abs(det) > 0)) throw new Error("bonevat: a bone's bind matrix is singular");
  const r = [
    [c00 / det, c01 / det, c02 / det],
    [c10 / det, c11 / det, c12 / det],
    [c20 / det, c21 / det, c22 / det],
  ];
  const t = [a[3], b[3], c[3]];
  return [
    [...r[0], -(r[0][0] * t[0] + r[0][1] * t[1] + r[0][2] * t[2])],
    [...r[1], -(r[1][0] * t[0] + r[1][1] * t[1] + r[1][2] * t[2])],
    [...r[2], -(r[2][0] * t[0] + r[2][1] * t[1] + r[2][2] * t[2])],
    [0, 0, 0, 1],
  ];
}

/** Whether two bakes' skeletons are one: the same bone names and parents in the same order. */
export function sameSkeleton(a, b) {
  const x = a.bones ?? [];
  const y = b.bones ?? [];
  return x.length === y.length && x.every((bone, i) => bone.name === y[i].name && bone.parent === y[i].parent);
}

/** The skeleton table texture (float32 RGBA, width = bones, SKELETON_ROWS rows) of jointSkeleton(). */
export function skeletonTexture(skeleton) {
  const width = skeleton.parents.length;
  const data = new Float32Array(4 * width * SKELETON_ROWS);
  const put = (x, y, v) => data.set(v, 4 * (y * width + x));
  for (let b = 0; b < width; b++) {
    put(b, 0, [skeleton.parents[b], skeleton.depth[b], 0, 0]);
    for (let r = 0; r < 3; r++) {
      put(b, 1 + r, skeleton.bind[b][r]);
      put(b, 4 + r, skeleton.inverseBind[b][r]);
    }
  }
  return floatTexture(data, width, SKELETON_ROWS);
}

function floatTexture(data, width, height) {
  const texture = new DataTexture(data, width, height, RGBAFormat, FloatType);
  texture.minFilter = NearestFilter;
  texture.magFilter = NearestFilter;
  texture.generateMipmaps = false;
  texture.flipY = false;
  texture.colorSpace = NoColorSpace;
  texture.needsUpdate = true;
  return texture;
}

// The pass's GLSL after the bake's library: the joint-space blend of one bone of one slot.
const POSE_GLSL = /* glsl */ `
uniform highp sampler2D bv_skeleton;
uniform highp sampler2D bv_slots;

// Row r (0, 1, 2) of a 3×4 matrix of the skeleton table as a mat4 (GLSL's are column-major).
mat4 bv_table_matrix(int bone, int first_row) {
    vec4 r0 = texelFetch(bv_skeleton, ivec2(bone, first_row), 0);
    vec4 r1 = texelFetch(bv_skeleton, ivec2(bone, first_row + 1), 0);
    vec4 r2 = texelFetch(bv_skeleton, ivec2(bone, first_row + 2), 0);
    return transpose(mat4(r0, r1, r2, vec4(0.0, 0.0, 0.0, 1.0)));
}

mat3 bv_quat_mat3(vec4 q) {
    float x = q.x, y = q.y, z = q.z, w = q.w;
    return mat3(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y),
                2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x),
                2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y));
}

// The unit quaternion of a rotation matrix (Shepperd: the largest of 4w², 4x², 4y², 4z² first).
vec4 bv_mat3_quat(mat3 m) {
    float m00 = m[0][0], m11 = m[1][1], m22 = m[2][2];
    float tr = m00 + m11 + m22;
    vec4 q;
    if (tr > 0.0) {
        float s = 2.0 * sqrt(tr + 1.0);
        q = vec4(m[1][2] - m[2][1], m[2][0] - m[0][2], m[0][1] - m[1][0], 0.25 * s * s) / s;
    } else if (m00 >= m11 && m00 >= m22) {
        float s = 2.0 * sqrt(1.0 + m00 - m11 - m22);
        q = vec4(0.25 * s * s, m[1][0] + m[0][1], m[2][0] + m[0][2], m[1][2] - m[2][1]) / s;
    } else if (m11 >= m22) {
        float s = 2.0 * sqrt(1.0 + m11 - m00 - m22);
        q = vec4(m[1][0] + m[0][1], 0.25 * s * s, m[2][1] + m[1][2], m[2][0] - m[0][2]) / s;
    } else {
        float s = 2.0 * sqrt(1.0 + m22 - m00 - m11);
        q = vec4(m[2][0] + m[0][2], m[2][1] + m[1][2], 0.25 * s * s, m[0][1] - m[1][0]) / s;
    }
    return normalize(q);
}

mat4 bv_affine(mat3 a, vec3 c) {
    return mat4(vec4(a[0], 0.0), vec4(a[1], 0.0), vec4(a[2], 0.0), vec4(c, 1.0));
}

// The bone's delta D at clip-local time t as the bake's skinning reads it for one influence of
// weight 1: frames interpolated as bv_skin does, then decoded (lbs: the quaternion normalised; dqs:
// the dual quaternion divided by its real part's norm; matrix: the rows as they are).
mat4 bv_delta(int clip, float t, bool loop, int bone) {
    int ra, rb;
    float u;
    bv_frame(clip, t, loop, ra, rb, u);
#if BV_POSE_MODE == 0
    vec4 m = bv_texel(ra, rb, u, bone, 0);
    vec4 q = bv_texel(ra, rb, u, bone, 1);
    mat3 a = m.w * bv_quat_mat3(q * inversesqrt(dot(q, q)));
    vec3 p = bv_pivots(ivec4(bone))[0].xyz;
    return bv_affine(a, p + m.xyz - a * p);
#elif BV_POSE_MODE == 1
    vec4 r = bv_texel(ra, rb, u, bone, 0);
    vec4 d = bv_texel(ra, rb, u, bone, 1);
    float inv = inversesqrt(dot(r, r));
    r *= inv;
    d *= inv;
    return bv_affine(bv_quat_mat3(r), 2.0 * (r.w * d.xyz - d.w * r.xyz + cross(r.xyz, d.xyz)));
#else
    vec4 r0 = bv_texel(ra, rb, u, bone, 0);
    vec4 r1 = bv_texel(ra, rb, u, bone, 1);
    vec4 r2 = bv_texel(ra, rb, u, bone, 2);
    mat3 a = transpose(mat3(r0.xyz, r1.xyz, r2.xyz));
    vec3 p = bv_pivots(ivec4(bone))[0].xyz;
    return bv_affine(a, p + vec3(r0.w, r1.w, r2.w) - a * p);
#endif
}

// A parent-relative transform as [R(q) S | t] (bonevat.decode.split_rotation): q the rotation of
// its linear part M with normalised columns, S = R(q)ᵀ M the rest (the per-axis scale of a TRS
// local; a uniform one in lbs and dqs), so that R(q) S gives M back within rounding.
void bv_trs(mat4 l, out vec3 t, out vec4 q, out mat3 s) {
    mat3 m = mat3(l);
    q = bv_mat3_quat(mat3(normalize(m[0]), normalize(m[1]), normalize(m[2])));
    s = transpose(bv_quat_mat3(q)) * m;
    t = l[3].xyz;
}

// sin x for x in [0, π] to float32's precision: GLSL ES leaves sin's precision to the driver (and
// SwiftShader's is coarser, 1e-5 off at weights other than ½). Odd Taylor series to x¹³ on [0, π/2]
// (remainder under 6e-8), sin(π - x) = sin x above it.
float bv_sin(float x) {
    x = min(x, 3.14159265 - x);
    float x2 = x * x;
    return x * (1.0 + x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (1.0 / 362880.0
           + x2 * (-1.0 / 39916800.0 + x2 * (1.0 / 6227020800.0)))))));
}

// The joint-space blend of two parent-relative transforms at weight w: slerp of the rotations on
// the short arc, lerp of the translations and scales. The half angle between the rotations comes
// from the chord and its complement (2 atan(|a - b|, |a + b|)), exact near 0 where acos of the dot
// product loses float32's digits; below 1e-6 the slerp is the lerp.
mat4 bv_blend_local(mat4 la, mat4 lb, float w) {
    vec3 ta, tb;
    mat3 sa, sb;
    vec4 qa, qb;
    bv_trs(la, ta, qa, sa);
    bv_trs(lb, tb, qb, sb);
    qb = dot(qa, qb) < 0.0 ? -qb : qb;
    float th = 2.0 * atan(length(qa - qb), length(qa + qb));
    vec4 q = th < 1e-6 ? mix(qa, qb, w) : bv_sin((1.0 - w) * th) * qa + bv_sin(w * th) * qb;
    q = normalize(q);
    mat3 s = mat3(mix(sa[0], sb[0], w), mix(sa[1], sb[1], w), mix(sa[2], sb[2], w));
    return bv_affine(bv_quat_mat3(q) * s, mix(ta, tb, w));
}

// The bone's blended delta: L = G_parent⁻¹ G of both clips (G = D bind), blended per joint, composed
// from the bone up to the root (bones × depth), times bind⁻¹.
mat4 bv_joint_delta(int bone, int clip_a, float t_a, bool loop_a, int clip_b, float t_b, bool loop_b, float w) {
    int b = bone;
    mat4 ga = bv_delta(clip_a, t_a, loop_a, b) * bv_table_matrix(b, 1);
    mat4 gb = bv_delta(clip_b, t_b, loop_b, b) * bv_table_matrix(b, 1);
    mat4 g = mat4(1.0);
    for (int i = 0; i <= BV_POSE_MAX_DEPTH; ++i) {
        int p = int(texelFetch(bv_skeleton, ivec2(b, 0), 0).x);
        if (p < 0) {
            g = bv_blend_local(ga, gb, w) * g;
            break;
        }
        mat4 bind_p = bv_table_matrix(p, 1);
        mat4 pa = bv_delta(clip_a, t_a, loop_a, p) * bind_p;
        mat4 pb = bv_delta(clip_b, t_b, loop_b, p) * bind_p;
        g = bv_blend_local(inverse(pa) * ga, inverse(pb) * gb, w) * g;
        ga = pa;
        gb = pb;
        b = p;
    }
    return g * bv_table_matrix(bone, 4);
}

// Texel k of a delta in the bake's encoding, as bonevat.decode.joint_texels: lbs (D(p) - p, s) and
// q, s the RMS length of the linear part's columns; dqs q and ½ (t, 0) q; q with w ≥ 0; matrix the
// rows [A | D(p) - p].
vec4 bv_encode(mat4 d, int bone, int k) {
    mat3 a = mat3(d);
#if BV_POSE_MODE == 0
    float s = sqrt((dot(a[0], a[0]) + dot(a[1], a[1]) + dot(a[2], a[2])) / 3.0);
    vec3 p = bv_pivots(ivec4(bone))[0].xyz;
    vec4 q = bv_mat3_quat(a / s);
    return k == 0 ? vec4(a * p + d[3].xyz - p, s) : (q.w < 0.0 ? -q : q);
#elif BV_POSE_MODE == 1
    vec4 r = bv_mat3_quat(a / sqrt((dot(a[0], a[0]) + dot(a[1], a[1]) + dot(a[2], a[2])) / 3.0));
    r = r.w < 0.0 ? -r : r;
    vec3 t = d[3].xyz;
    // dual part: ½ (t, 0) r
    vec4 dual = 0.5 * vec4(t * r.w + cross(t, r.xyz), -dot(t, r.xyz));
    return k == 0 ? r : dual;
#else
    vec3 p = bv_pivots(ivec4(bone))[0].xyz;
    vec3 m = a * p + d[3].xyz - p;
    mat4 rows = transpose(d);
    return vec4(rows[k].xyz, m[k]);
#endif
}

out highp vec4 bv_pose_out;

// One texel of a slot's pose row: bone = x / texels, k = x mod texels, slot = y.
void bv_pose_fragment() {
    ivec2 xy = ivec2(gl_FragCoord.xy);
    int bone = xy.x / BV_TEXELS_PER_BONE;
    int k = xy.x - bone * BV_TEXELS_PER_BONE;
    vec4 a = texelFetch(bv_slots, ivec2(0, xy.y), 0);  // clip, start, speed, loop
    vec4 b = texelFetch(bv_slots, ivec2(1, xy.y), 0);
    vec4 f = texelFetch(bv_slots, ivec2(2, xy.y), 0);  // fade start, 1 / duration, held weight
    float w = clamp(f.z + (bv_time - f.x) * f.y, 0.0, 1.0);
    mat4 d = bv_joint_delta(bone, int(a.x + 0.5), bv_clip_time(bv_time, a.y, a.z), a.w > 0.5,
                            int(b.x + 0.5), bv_clip_time(bv_time, b.y, b.z), b.w > 0.5, w);
    bv_pose_out = bv_encode(d, bone, k);
}

void main() {
    bv_pose_fragment();
}
`;

const POSE_VERTEX = /* glsl */ `
in vec3 position;
void main() {
    gl_Position = vec4(position.xy, 0.0, 1.0);
}
`;

/**
 * GLSL for a fading instance's vertex shader, after the bake's library: skin from the slot's pose
 * row (bv_pose, the pass's target) with the same per-influence skinning as bv_skin.
 */
export function skinPoseGlsl(mode) {
  const fetch = (k, none) => `bv_pose_texels(slot, bones, ${k}, ${none})`;
  const body = {
    lbs: `    bv_lbs(${fetch(1, "vec4(0.0, 0.0, 0.0, 1.0)")}, ${fetch(0, "vec4(0.0)")}, bv_pivots(bones), weights,
           position, normal, tangent, out_position, out_normal, out_tangent);`,
    matrix: `    bv_matrix(${fetch(0, "vec4(0.0)")}, ${fetch(1, "vec4(0.0)")}, ${fetch(2, "vec4(0.0)")}, bv_pivots(bones),
              weights, position, normal, tangent, out_position, out_normal, out_tangent);`,
    dqs: `    vec4 br, bd;
    bv_dqs_blend(${fetch(0, "vec4(0.0, 0.0, 0.0, 1.0)")}, ${fetch(1, "vec4(0.0)")}, weights, br, bd);
    out_position = bv_dqs_point(br, bd, position);
    out_normal = normalize(bv_rotate(br, normal));
    out_tangent = normalize(bv_rotate(br, tangent));`,
  }[mode];
  return /* glsl */ `
uniform highp sampler2D bv_pose;

// Texel k of the four influences' bones in a slot's pose row (column i: influence i's).
mat4 bv_pose_texels(int slot, ivec4 bones, int k, vec4 none) {
    mat4 m = mat4(none, none, none, none);
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) {
        m[i] = texelFetch(bv_pose, ivec2(bones[i] * BV_TEXELS_PER_BONE + k, slot), 0);
    }
    return m;
}

// Skin one vertex from the pose row of slot \`slot\` (a joint-space cross-fade, blended by the pose pass).
void bv_skin_pose(int slot, vec3 position, vec3 normal, vec3 tangent, vec4 color, vec2 uv1, vec2 uv2,
                  out vec3 out_position, out vec3 out_normal, out vec3 out_tangent) {
    ivec4 bones;
    vec4 weights;
    bv_influences(color, uv1, uv2, bones, weights);
${body}
}
`;
}

/**
 * The pose pass of one bake: slots, the slot table, the skeleton table and the pose target, and the
 * draw that fills the taken slots' rows. Owned by a BonevatBake (bake.poses), shared by its crowds.
 */
export class PosePass {
  constructor(bake, { slots = 16 } = {}) {
    const mode = bake.meta.mode;
    if (!(mode in TEXELS_PER_BONE)) {
      throw new Error(`bonevat: bake "${bake.meta.name}" is mode ${mode}: joint-space fades need lbs, dqs or matrix`);
    }
    this.bake = bake;
    this.skeleton = jointSkeleton(bake.meta);
    this.texels = TEXELS_PER_BONE[mode];
    this.width = this.skeleton.parents.length * this.texels;
    this.owners = []; // slot → owner token, or null
    this.skeletonTexture = skeletonTexture(this.skeleton);
    this.scene = new Scene();
    this.camera = new OrthographicCamera();
    const geometry = new BufferGeometry(); // one triangle over the whole target
    geometry.setAttribute("position", new BufferAttribute(new Float32Array([-1, -1, 0, 3, -1, 0, -1, 3, 0]), 3));
    this.uniforms = {
      bv_bones: bake.uniforms.bv_bones,
      bv_time: bake.uniforms.bv_time,
      bv_skeleton: { value: this.skeletonTexture },
      bv_slots: { value: null },
    };
    this.material = new RawShaderMaterial({
      glslVersion: GLSL3,
      uniforms: this.uniforms,
      vertexShader: "precision highp float;\nprecision highp int;\n" + POSE_VERTEX,
      fragmentShader: [
        "precision highp float;",
        "precision highp int;",
        `#define BV_INTERPOLATE ${bake.interpolate ? 1 : 0}`,
        `#define BV_ROW_ORIGIN_TOP ${bake.rowOriginTop ? 1 : 0}`,
        `#define BV_POSE_MODE ${{ lbs: 0, dqs: 1, matrix: 2 }[mode]}`,
        `#define BV_POSE_MAX_DEPTH ${this.skeleton.maxDepth}`,
        "uniform highp sampler2D bv_bones;",
        "uniform float bv_time;",
        bake.glsl,
        POSE_GLSL,
      ].join("\n"),
      depthTest: false,
      depthWrite: false,
    });
    this.mesh = new Mesh(geometry, this.material);
    this.mesh.frustumCulled = false;
    this.scene.add(this.mesh);
    this.resize(slots);
    this.dirty = true;
  }

  resize(slots) {
    const old = this.slotData;
    this.capacity = slots;
    this.slotData = new Float32Array(4 * SLOT_TEXELS * slots);
    if (old) this.slotData.set(old.subarray(0, Math.min(old.length, this.slotData.length)));
    this.slotTexture?.dispose();
    this.slotTexture = floatTexture(this.slotData, SLOT_TEXELS, slots);
    this.uniforms.bv_slots.value = this.slotTexture;
    const target = new WebGLRenderTarget(this.width, slots, {
      type: FloatType,
      format: RGBAFormat,
      minFilter: NearestFilter,
      magFilter: NearestFilter,
      depthBuffer: false,
      generateMipmaps: false,
    });
    target.texture.colorSpace = NoColorSpace;
    this.target?.dispose();
    this.target = target;
    this.bake.uniforms.bv_pose.value = target.texture;
    while (this.owners.length < slots) this.owners.push(null);
  }

  /** Slots taken. */
  get used() {
    return this.owners.reduce((n, o) => n + (o === null ? 0 : 1), 0);
  }

  /** Take a slot for `owner`; returns its index (the target grows when every slot is taken). */
  acquire(owner) {
    let slot = this.owners.indexOf(null);
    if (slot < 0) {
      slot = this.capacity;
      this.resize(this.capacity * 2);
    }
    this.owners[slot] = owner;
    this.dirty = true;
    return slot;
  }

  release(slot) {
    this.owners[slot] = null;
    this.dirty = true;
  }

  /** Slot `slot` blends (clip, start, speed, loop) `from` into `to`, weight clamp(held + (time - at) * rate). */
  write(slot, from, to, at, rate, held) {
    this.slotData.set([...from, ...to, at, rate, held, 0], 4 * SLOT_TEXELS * slot);
    this.slotTexture.needsUpdate = true;
    this.dirty = true;
  }

  /**
   * Fill the taken slots' rows at the bake's current time: nothing when no slot is taken, or when
   * the rows already hold this time's poses (several crowds of one bake update once a frame each).
   */
  render(renderer) {
    let rows = 0;
    for (let s = 0; s < this.owners.length; s++) if (this.owners[s] !== null) rows = s + 1;
    if (!rows) return false;
    const time = this.bake.time;
    if (!this.dirty && this.renderedTime === time && this.renderedBy === renderer) return false;
    this.dirty = false;
    this.renderedTime = time;
    this.renderedBy = renderer;
    const previous = renderer.getRenderTarget();
    this.target.scissor.set(0, 0, this.width, rows);
    this.target.scissorTest = true;
    renderer.setRenderTarget(this.target);
    renderer.render(this.scene, this.camera);
    renderer.setRenderTarget(previous);
    return true;
  }

  dispose() {
    this.target.dispose();
    this.slotTexture.dispose();
    this.skeletonTexture.dispose();
    this.material.dispose();
    this.mesh.geometry.dispose();
  }
}
