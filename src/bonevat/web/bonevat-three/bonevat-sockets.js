// bonevat-three sockets: props that follow a bone of every crowd instance, on the GPU, and the bone's
// matrix on the CPU for gameplay (docs/shaders.md, "Sockets"). The crowds and the bake call these as
// methods (bonevat-three.js and bonevat-lod.js import this module; it imports only three.js):
//
//   const swords = crowd.attach(swordMesh, "hand_r", offset);   // drawn with the crowd (its child)
//   const m = crowd.boneMatrixAt(7, "hand_r", bake.time);       // instance 7's hand, crowd space
//   const h = bake.boneMatrixAt({ clip: "Run", start: 0, speed: 1, matrix }, "hand_r", bake.time);
//
// The GPU side runs the bake's own GLSL (bv_bone_transform, shaders/bonevat.glsl); the CPU side reads
// the same texels from the loaded texture and blends them as bonevat.decode.bone_transform does.

import { DataUtils, HalfFloatType, InstancedMesh, Matrix4, Quaternion, Vector3 } from "three";

/** A bone's index in the bake's skeleton, by name (sockets.bones) or index. Throws on an unknown bone. */
export function boneIndex(bake, bone) {
  const names = bake.meta.bones.map((b) => b.name);
  const i = typeof bone === "number" ? bone : names.indexOf(bone);
  if (!Number.isInteger(i) || i < 0 || i >= names.length) {
    throw new Error(`bonevat: bake "${bake.meta.name}" has no bone ${JSON.stringify(bone)}; bones are: ${names.join(", ")}`);
  }
  if (!bake.meta.bones[i].bind) {
    throw new Error(`bonevat: bake "${bake.meta.name}" stores no bind matrices (bones[].bind): bake it again`);
  }
  return i;
}

// Texel k of `bone` in texture row `row` (texture.layout.address, the split form: it is the one-row
// form where a frame fits one line), as floats, whichever way up the loaded texture is.
function boneTexel(bake, row, bone, k) {
  const lay = bake.meta.texture.layout;
  const part = Math.floor(bone / lay.slots_per_row);
  const texRow = row * lay.rows_per_frame + part;
  const block = Math.floor(texRow / lay.height);
  const x = block * lay.block_width + lay.texels_per_bone * (bone - part * lay.slots_per_row) + k;
  let y = texRow - block * lay.height;
  const { data, width, height } = bake.texture.image;
  if (!bake.rowOriginTop) y = height - 1 - y;
  const i = 4 * (y * width + x);
  const v = [data[i], data[i + 1], data[i + 2], data[i + 3]];
  return bake.texture.type === HalfFloatType ? v.map((h) => DataUtils.fromHalfFloat(h)) : v;
}

// Frames in sections (bonevat.decode.ClipRows.sections): the last section [K, F, m] starting at or
// before the key-interval time x gives the frame F + (x − K) · m.
function sectionFrame(clip, local) {
  const x = local * clip.keyRate;
  let s = clip.sections[0];
  for (const r of clip.sections) if (x >= r[0]) s = r;
  return s[1] + (x - s[0]) * s[2];
}

// bonevat.decode.frame_position: clip-local time → (frame a, frame b, fraction u).
function framePosition(clip, t, loop) {
  if (clip.frames < 2 || clip.period <= 0) return [0, 0, 0];
  const last = clip.frames - 1;
  const local = loop ? t - clip.period * Math.floor(t / clip.period) : Math.min(Math.max(t, 0), clip.duration);
  const f = !loop && t >= clip.duration ? last : clip.sections ? sectionFrame(clip, local) : local * clip.rate;
  const a = Math.min(Math.floor(f), last);
  return [a, a < last ? a + 1 : loop ? 0 : last, Math.min(f - a, 1)];
}

/**
 * The bone's transform at clip-local time t, bone space → the character's model space: G = D · bind,
 * as bonevat.decode.bone_transform and the shaders' bv_bone_transform compute it. Returns a Matrix4.
 */
export function boneTransform(bake, bone, clip, t, loop = true, target = new Matrix4()) {
  const b = boneIndex(bake, bone);
  const c = bake.clips[bake.clipIndex(clip)];
  const first = bake.meta.clips[c.index].first_row;
  const [fa, fb, u] = framePosition(c, t, loop);
  const texel = (k) => {
    const ta = boneTexel(bake, first + fa, b, k);
    if (!bake.interpolate) return ta;
    const tb = boneTexel(bake, first + fb, b, k);
    return ta.map((x, i) => x + (tb[i] - x) * u);
  };
  const bind = bake.meta.bones[b].bind; // rows
  const L = new Matrix4().set(...bind[0].slice(0, 3), 0, ...bind[1].slice(0, 3), 0, ...bind[2].slice(0, 3), 0, 0, 0, 0, 1);
  const o = new Vector3(bind[0][3], bind[1][3], bind[2][3]);
  const mode = bake.meta.mode;
  const A = new Matrix4();
  const origin = new Vector3();
  if (mode === "lbs" || mode === "matrix") {
    const p = new Vector3(...bake.meta.bones[b].pivot);
    let m;
    if (mode === "lbs") {
      const t0 = texel(0);
      const q = texel(1);
      A.makeRotationFromQuaternion(new Quaternion(...q).normalize()).multiplyScalar(t0[3]);
      A.elements[15] = 1;
      m = new Vector3(t0[0], t0[1], t0[2]);
    } else {
      const [r0, r1, r2] = [texel(0), texel(1), texel(2)];
      A.set(r0[0], r0[1], r0[2], 0, r1[0], r1[1], r1[2], 0, r2[0], r2[1], r2[2], 0, 0, 0, 0, 1);
      m = new Vector3(r0[3], r1[3], r2[3]);
    }
    origin.copy(o).sub(p).applyMatrix4(A).add(p).add(m); // p + m + A (o − p)
  } else if (mode === "dqs") {
    const r = texel(0);
    const d = texel(1);
    const n = Math.hypot(...r);
    const [rx, ry, rz, rw] = r.map((x) => x / n);
    const [dx, dy, dz, dw] = d.map((x) => x / n);
    A.makeRotationFromQuaternion(new Quaternion(rx, ry, rz, rw));
    const cross = [ry * dz - rz * dy, rz * dx - rx * dz, rx * dy - ry * dx];
    const trans = new Vector3(2 * (rw * dx - dw * rx + cross[0]), 2 * (rw * dy - dw * ry + cross[1]), 2 * (rw * dz - dw * rz + cross[2]));
    origin.copy(o).applyMatrix4(A).add(trans);
  } else {
    throw new Error(`bonevat: the ${mode} mode has no bones to attach to`);
  }
  target.multiplyMatrices(A, L);
  target.setPosition(origin);
  return target;
}

/**
 * Matrix of `bone` of one instance at scene time `time`: the instance's `matrix` (a Matrix4, default
 * identity) times the bone's transform at its playback `{ clip, start = 0, speed = 1, loop = true }`
 * (clip time (time − start) · speed, as the shaders' bv_clip_time), times `offset` (bone space)
 * when given. `bake.boneMatrixAt(instance, bone, time)` calls this.
 */
export function instanceBoneMatrix(bake, instance, bone, time, offset = null, target = new Matrix4()) {
  const { clip = 0, start = 0, speed = 1, loop = true, matrix = null } = instance;
  const c = typeof clip === "number" ? Math.round(clip) : clip;
  boneTransform(bake, bone, c, (time - start) * speed, loop, target);
  if (offset) target.multiply(offset);
  return matrix ? target.premultiply(matrix) : target;
}

/**
 * Matrix of `bone` of crowd instance `instance` at scene time `time` (the crowd's clock,
 * `bake.time`), in the crowd's space, for gameplay: the instance's matrix times the bone's
 * transform at that instance's playback (clip, start, speed, loop), times `offset` (bone space)
 * when given. Any crowd with getPlayback(i) and getMatrixAt(i) (BonevatCrowd, LodCrowd);
 * `crowd.boneMatrixAt(instance, bone, time)` calls this.
 */
export function boneMatrixAt(crowd, instance, bone, time, offset = null, target = new Matrix4()) {
  const play = { ...crowd.getPlayback(instance), matrix: crowd.getMatrixAt(instance) };
  return instanceBoneMatrix(crowd.bake, play, bone, time, offset, target);
}

/** The GLSL of a prop's vertex stage: bv_bone_transform of the instance's playback, times the offset. */
function socketVertex(hooks) {
  return [
    hooks.main,
    "mat4 bv_socket = bv_socket_place * bv_bone_transform(bv_socket_bone, int(bv_socket_playback.x + 0.5),",
    "    bv_clip_time(bv_time, bv_socket_playback.y, bv_socket_playback.z), bv_socket_playback.w > 0.5) * bv_socket_offset;",
  ].join("\n");
}

// Where a prop's instance finds its playback and placement: by default the per-instance bv_playback
// attribute, placed by three.js's instanceMatrix (an InstancedMesh beside a BonevatCrowd).
const ATTRIBUTE_HOOKS = {
  key: "attribute",
  pars: "attribute vec4 bv_playback;",
  main: "vec4 bv_socket_playback = bv_playback;\nmat4 bv_socket_place = mat4(1.0);",
  uniforms: {},
};

/**
 * Draw `propMesh` (its geometry and material) once per instance of `crowd`, following `bone` (name
 * or index) with `offset` (a Matrix4 in the bone's space): an InstancedMesh sharing the crowd's
 * instance matrices and playback, its material patched to run bv_bone_transform on the GPU. Add it
 * to the crowd (`crowd.attach` does: it then moves with the crowd); it draws as many instances as
 * the crowd.
 */
export function attach(crowd, propMesh, bone, offset = new Matrix4()) {
  const bake = crowd.bake;
  const index = boneIndex(bake, bone);
  const geometry = propMesh.geometry.clone();
  geometry.setAttribute("bv_playback", crowd.playback);
  const material = patchSocketMaterial(bake, propMesh.material.clone());
  const uniforms = { bv_socket_bone: { value: index }, bv_socket_offset: { value: offset.clone() } };
  material.userData.bvSocket = uniforms;
  const prop = new InstancedMesh(geometry, material, crowd.capacity);
  prop.instanceMatrix = crowd.meshes[0].instanceMatrix; // the crowd's, shared
  prop.count = crowd.count;
  prop.frustumCulled = false; // the prop moves with the bone, beyond its own bounds
  prop.name = `bonevat-socket:${bake.meta.bones[index].name}`;
  prop.onBeforeRender = () => {
    prop.count = crowd.count;
  };
  prop.socket = { crowd, bone: index, uniforms };
  return prop;
}

/**
 * Patch a three.js material to draw a prop following a bone (see attach). Returns the material.
 * `hooks` (optional) says where an instance's playback and placement come from: `{ key, pars, main,
 * uniforms }`, GLSL declarations and main()'s first statements defining `vec4 bv_socket_playback`
 * (clip, start, speed, loop) and `mat4 bv_socket_place` (applied after the bone's transform), the
 * uniforms they read, and a key telling the programs apart (LodCrowd reads its instance texture).
 */
export function patchSocketMaterial(bake, material, hooks = ATTRIBUTE_HOOKS) {
  const previous = material.onBeforeCompile;
  const previousKey = material.customProgramCacheKey;
  material.onBeforeCompile = (shader, renderer) => {
    previous.call(material, shader, renderer);
    Object.assign(shader.uniforms, bake.uniforms, hooks.uniforms, material.userData.bvSocket);
    const pars = [
      "#define BONEVAT_SOCKET 1",
      `#define BV_INTERPOLATE ${bake.interpolate ? 1 : 0}`,
      `#define BV_ROW_ORIGIN_TOP ${bake.rowOriginTop ? 1 : 0}`,
      "uniform highp sampler2D bv_bones;",
      "uniform float bv_time;",
      "uniform int bv_socket_bone;",
      "uniform mat4 bv_socket_offset;",
      hooks.pars,
      bake.glsl,
      "",
    ].join("\n");
    const steps = [
      ["#include <common>", "#include <common>\n" + pars],
      ["void main() {", "void main() {\n" + socketVertex(hooks)],
      ["#include <beginnormal_vertex>", "vec3 objectNormal = mat3(bv_socket) * vec3(normal);\n#ifdef USE_TANGENT\nvec3 objectTangent = mat3(bv_socket) * vec3(tangent.xyz);\n#endif"],
      ["#include <begin_vertex>", "vec3 transformed = (bv_socket * vec4(position, 1.0)).xyz;"],
    ];
    let vs = shader.vertexShader;
    for (const [find, replace] of steps) {
      if (find === "#include <beginnormal_vertex>" && !vs.includes(find)) continue; // depth, distance
      if (!vs.includes(find)) throw new Error(`bonevat: this three.js vertex shader has no "${find}" to patch`);
      vs = vs.replace(find, replace);
    }
    shader.vertexShader = vs;
  };
  material.customProgramCacheKey = () => `${previousKey.call(material)}|bonevat-socket:${hooks.key}:${bake.cacheKey}`;
  material.vertexColors = false;
  material.needsUpdate = true;
  return material;
}
