// bonevat-three: play a bonevat bake (bone-level vertex animation texture) in three.js / WebGL2.
//
//   import { loadBonevat } from "bonevat-three";
//   const crowd = await loadBonevat("bakes/soldier/", { count: 1000 });   // a THREE.Group
//   scene.add(crowd);
//   crowd.setPlayback(7, { clip: "Run", start: 0.3, speed: 1.2 });        // per instance, once
//   crowd.setMatrixAt(7, matrix);
//   renderer.setAnimationLoop((ms) => { crowd.bake.time = ms / 1000; renderer.render(scene, camera); });
//
// The skinning math is not in this file: it is the bake's own GLSL library (shaders/bonevat.glsl,
// specialised by `bonevat bake`), fetched at load time and spliced into three.js's materials. This
// module only carries it across: attribute names, the row origin of EXRLoader's texture, and the
// hooks that make every mesh material, the depth and the distance material run it.

import {
  Box3,
  BufferAttribute,
  BufferGeometry,
  DataTexture,
  DataUtils,
  FloatType,
  GLSL3,
  Group,
  HalfFloatType,
  InstancedBufferAttribute,
  InstancedBufferGeometry,
  InstancedMesh,
  Matrix4,
  Mesh,
  MeshBasicMaterial,
  MeshDepthMaterial,
  MeshDistanceMaterial,
  NearestFilter,
  NoBlending,
  NoColorSpace,
  OrthographicCamera,
  PointLight,
  Points,
  RawShaderMaterial,
  RGBADepthPacking,
  RGBAFormat,
  Scene,
  Sphere,
  Vector3,
  WebGLRenderTarget,
} from "three";
import { EXRLoader } from "three/addons/loaders/EXRLoader.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { attach as attachProp, boneMatrixAt as crowdBoneMatrix, instanceBoneMatrix } from "./bonevat-sockets.js";

export const VERSION = "0.1.0";

// The glTF attributes of an encoded mesh and the names this module gives them, so that three.js
// neither multiplies the albedo by the skin weights (COLOR_0 would switch on vertexColors) nor
// clashes with a material that reads UV channel 1 (TEXCOORD_1 is bone indices, not a UV set).
export const ATTRIBUTES = { color: "bv_color", uv1: "bv_uv1", uv2: "bv_uv2" };

// Per-instance playback, a vec4: clip index, start time (s), speed, loop (1) or clamp (0).
// A mesh without the attribute plays clip 0 from time 0 at speed 1, looping.
export const DEFAULT_PLAYBACK = Object.freeze([0, 0, 1, 1]);

// Per-instance cross-fade, two vec4s: bv_fade = the incoming clip's (clip, start, speed, loop);
// bv_fade_w = (fade start, 1 / duration, held weight, code), the weight clamp(held + (time - start)
// / duration, 0, 1); code -1: no fade (bv_skin), -2: mesh-space fade (bv_skin_blend), a slot ≥ 0:
// joint-space fade, skinned from that slot's pose row (bv_skin_pose).
export const DEFAULT_FADE = Object.freeze([0, 0, 1, 1]);
export const NO_FADE = Object.freeze([0, 0, 0, -1]);
const MESH_FADE = -2;

// three.js's EXRLoader stores the EXR's scanlines bottom-up (texel row 0 = the last scanline,
// examples/jsm/loaders/EXRLoader.js: outLineOffset = (height - 1 - line) * outLineWidth);
// bonevat's texture rows count from the first scanline, so the shaders flip (BV_ROW_ORIGIN_TOP 0).
export const EXR_LOADER_ROW_ORIGIN_TOP = false;

const patched = new WeakMap(); // material → the cache key of the bake it skins with (clones are not)

// What bv_pose holds before a bake's first joint-space fade: one texel, never read (no slot taken).
const EMPTY_POSE = new DataTexture(new Float32Array(4), 1, 1, RGBAFormat, FloatType);
EMPTY_POSE.needsUpdate = true;

/**
 * The clip table of a bake's metadata: [{ name, index, frames, rate, duration, period, closed,
 * sections, keyRate }]; sections: the clip's [[K, F, m], ...] (bonevat.json clips[].sections.runs) or
 * null for evenly spaced frames, keyRate: their key intervals per second.
 */
export function clipTable(meta) {
  return meta.clips.map((c, index) => ({
    name: c.name,
    index,
    frames: c.frames,
    rate: c.rate,
    duration: c.duration,
    period: c.loop_period,
    closed: c.closed,
    sections: c.sections ? c.sections.runs : null,
    keyRate: c.sections ? c.sections.key_rate : 0,
  }));
}

function joinUrl(base, file) {
  return base.endsWith("/") ? base + file : base + "/" + file;
}

function hashText(text) {
  let h = 0x811c9dc5;
  for (let i = 0; i < text.length; i++) {
    h ^= text.charCodeAt(i);
    h = Math.imul(h, 0x01000193);
  }
  return (h >>> 0).toString(16).padStart(8, "0");
}

// Texel (x, y) of a three.js RGBA data texture as floats, rows as stored.
function texel(texture, x, y) {
  const { data, width } = texture.image;
  const i = 4 * (y * width + x);
  const v = [data[i], data[i + 1], data[i + 2], data[i + 3]];
  return texture.type === HalfFloatType ? v.map((h) => DataUtils.fromHalfFloat(h)) : v;
}

// Which way up the loaded texture is: bone 0's pivot (metadata) against the first and the last
// stored row. Modes without a pivot row fall back to EXRLoader's documented order.
function detectRowOriginTop(meta, texture) {
  if (!meta.texture.layout.pivot || !meta.bones.length) return EXR_LOADER_ROW_ORIGIN_TOP;
  const want = meta.bones[0].pivot;
  const err = (y) => {
    const v = texel(texture, 0, y);
    return Math.max(...want.map((w, k) => Math.abs(w - v[k])));
  };
  return err(0) < err(texture.image.height - 1);
}

// Reverse the stored rows of an RGBA data texture in place.
function flipRows(texture) {
  const { data, width, height } = texture.image;
  const line = 4 * width;
  const tmp = data.slice(0, line);
  for (let y = 0; y < height >> 1; y++) {
    const a = y * line;
    const b = (height - 1 - y) * line;
    tmp.set(data.subarray(a, a + line));
    data.copyWithin(a, b, b + line);
    data.set(tmp, b);
  }
  texture.needsUpdate = true;
}

/** The skin's attributes under this module's names; the bake's culling bounds (every clip). */
function prepareGeometry(source, bounds) {
  const geometry = new BufferGeometry();
  for (const [name, attribute] of Object.entries(source.attributes)) {
    geometry.setAttribute(ATTRIBUTES[name] ?? name, attribute);
  }
  geometry.setIndex(source.index);
  for (const g of source.groups) geometry.addGroup(g.start, g.count, g.materialIndex);
  geometry.name = source.name;
  if (bounds) {
    geometry.boundingBox = bounds.clone();
    geometry.boundingSphere = bounds.getBoundingSphere(new Sphere());
  }
  return geometry;
}

function clipBounds(item) {
  const box = new Box3();
  for (const b of item.bounds ?? []) {
    box.expandByPoint(new Vector3(...b.min));
    box.expandByPoint(new Vector3(...b.max));
  }
  return box.isEmpty() ? null : box;
}

/**
 * A loaded bake: metadata, bone texture, the bake's GLSL library, its meshes in the order of
 * `bonevat eval` (glTF nodes in order, then primitives), the clip table, and the uniforms shared
 * by every material patched for it.
 */
export class BonevatBake {
  constructor({ url, meta, texture, glsl, parts, interpolate = true, rowOriginTop, fades = true }) {
    this.url = url;
    this.meta = meta;
    this.texture = texture;
    this.glsl = glsl;
    this.parts = parts; // [{ name, item, geometry, material }]
    this.interpolate = interpolate;
    this.rowOriginTop = rowOriginTop;
    this.clips = clipTable(meta);
    this.uniforms = { bv_bones: { value: texture }, bv_time: { value: 0 }, bv_pose: { value: EMPTY_POSE } };
    // whether patched materials carry cross-fades (bv_skin_blend, bv_skin_pose) beside bv_skin
    this.fades = fades;
    this._poses = null;
    this.wide = meta.meshes.influences.layout === "wide11";
    // three.js caches programs by onBeforeCompile's source text, the same for every bake: the key
    // tells bakes (their GLSL: clip table, layout) and options apart.
    this.cacheKey = `bonevat:${hashText(glsl)}:${interpolate ? 1 : 0}:${rowOriginTop ? 1 : 0}:${fades ? 1 : 0}`;
  }

  /** Scene time in seconds; every instance's clip time is (time - start) * speed. */
  get time() {
    return this.uniforms.bv_time.value;
  }

  set time(t) {
    this.uniforms.bv_time.value = t;
  }

  /** Index of a clip by name (or an index, checked). Throws on an unknown clip. */
  clipIndex(clip) {
    if (typeof clip === "number") {
      if (clip >= 0 && clip < this.clips.length && Number.isInteger(clip)) return clip;
    } else {
      const found = this.clips.find((c) => c.name === clip);
      if (found) return found.index;
    }
    const names = this.clips.map((c) => c.name).join(", ");
    throw new Error(`bonevat: bake "${this.meta.name}" has no clip ${JSON.stringify(clip)}; clips are: ${names}`);
  }

  /** The pose pass of joint-space fades (made on first use; throws for a bake without bones[].bind). */
  get poses() {
    this._poses ??= new PosePass(this);
    return this._poses;
  }

  /**
   * GLSL spliced after three.js's <common> chunk: declarations and the bake's library, with the
   * cross-fades' attributes and bv_skin_pose when `fades`.
   */
  parsVertex(fades = this.fades) {
    // the library's bv_skin_pose where the bake's GLSL has it (compiled in with BV_JOINT_POSE 1),
    // else this module's (the same skinning), for bakes from before the library had it
    const own = this.glsl.includes("void bv_skin_pose(");
    const fadePars = fades
      ? [
          "attribute vec4 bv_fade;",
          "attribute vec4 bv_fade_w;",
          own ? "" : skinPoseGlsl(this.meta.mode),
        ]
      : [];
    return [
      "#define BONEVAT 1",
      `#define BV_INTERPOLATE ${this.interpolate ? 1 : 0}`,
      `#define BV_ROW_ORIGIN_TOP ${this.rowOriginTop ? 1 : 0}`,
      "uniform highp sampler2D bv_bones;",
      "uniform float bv_time;",
      fades ? "#define BV_JOINT_POSE 1\nuniform highp sampler2D bv_pose;" : "",
      "attribute vec4 bv_playback;",
      "attribute vec4 bv_color;",
      "attribute vec2 bv_uv1;",
      this.wide ? "attribute vec2 bv_uv2;" : "",
      this.glsl,
      ...fadePars,
      "",
    ].join("\n");
  }

  /**
   * GLSL run first in main(): skin position, normal and tangent once; with `fades`, by the
   * instance's fade (bv_fade_w's code: its pose row, the mesh-space blend, or bv_skin).
   */
  skinVertex(fades = this.fades) {
    const skin = [
      "  bv_skin(position, normal, bv_tangent_in, bv_color, bv_uv1, bv_uv2_in, int(bv_playback.x + 0.5),",
      "          bv_clip_time(bv_time, bv_playback.y, bv_playback.z), bv_playback.w > 0.5,",
      "          bv_position, bv_normal, bv_tangent);",
    ];
    const fade = [
      "  int bv_code = int(floor(bv_fade_w.w + 0.5));",
      "  if (bv_code >= 0) {",
      "    bv_skin_pose(position, normal, bv_tangent_in, bv_color, bv_uv1, bv_uv2_in, bv_code,",
      "                 bv_position, bv_normal, bv_tangent);",
      "  } else if (bv_code == -2) {",
      "    float bv_w = clamp(bv_fade_w.z + (bv_time - bv_fade_w.x) * bv_fade_w.y, 0.0, 1.0);",
      "    bv_skin_blend(position, normal, bv_tangent_in, bv_color, bv_uv1, bv_uv2_in, int(bv_playback.x + 0.5),",
      "                  bv_clip_time(bv_time, bv_playback.y, bv_playback.z), int(bv_fade.x + 0.5),",
      "                  bv_clip_time(bv_time, bv_fade.y, bv_fade.z), bv_w, bv_playback.w > 0.5,",
      "                  bv_position, bv_normal, bv_tangent);",
      "  } else {",
      ...skin.map((l) => "  " + l),
      "  }",
    ];
    return [
      "vec3 bv_position, bv_normal, bv_tangent;",
      "{",
      "#ifdef USE_TANGENT",
      "  vec3 bv_tangent_in = tangent.xyz;",
      "#else",
      "  vec3 bv_tangent_in = vec3(1.0, 0.0, 0.0);",
      "#endif",
      `  vec2 bv_uv2_in = ${this.wide ? "bv_uv2" : "vec2(0.0)"};`,
      ...(fades ? fade : skin),
      "}",
    ].join("\n");
  }

  /** Rewrite a three.js vertex shader (any mesh, depth or distance material) to skin with this bake. */
  patchVertexShader(vertexShader) {
    const steps = [
      ["#include <common>", "#include <common>\n" + this.parsVertex()],
      ["void main() {", "void main() {\n" + this.skinVertex()],
      [
        "#include <beginnormal_vertex>",
        "vec3 objectNormal = bv_normal;\n#ifdef USE_TANGENT\nvec3 objectTangent = bv_tangent;\n#endif",
      ],
      ["#include <begin_vertex>", "vec3 transformed = bv_position;\n#ifdef USE_ALPHAHASH\nvPosition = bv_position;\n#endif"],
    ];
    let out = vertexShader;
    for (const [find, replace] of steps) {
      if (find === "#include <beginnormal_vertex>" && !out.includes(find)) continue; // depth, distance
      if (!out.includes(find)) {
        throw new Error(`bonevat: this three.js vertex shader has no "${find}" to patch`);
      }
      out = out.replace(find, replace);
    }
    return out;
  }

  /**
   * Make a material skin with this bake (every built-in mesh material, MeshDepthMaterial and
   * MeshDistanceMaterial). Returns the material. A material already patched for another bake is
   * refused: clone it first.
   */
  patchMaterial(material) {
    const owner = patched.get(material);
    if (owner === this.cacheKey) return material;
    if (owner !== undefined) {
      throw new Error("bonevat: this material is already patched for another bake; patch a clone");
    }
    if (material.isShaderMaterial) {
      throw new Error("bonevat: ShaderMaterial is not patched; splice bake.parsVertex() and bake.skinVertex() yourself");
    }
    patched.set(material, this.cacheKey);
    material.vertexColors = false; // COLOR_0 holds skin weights, not a colour
    material.defaultAttributeValues = {
      ...(material.defaultAttributeValues ?? {}),
      bv_playback: [...DEFAULT_PLAYBACK],
      bv_fade: [...DEFAULT_FADE],
      bv_fade_w: [...NO_FADE],
    };
    const previous = material.onBeforeCompile;
    const previousKey = material.customProgramCacheKey;
    material.onBeforeCompile = (shader, renderer) => {
      previous.call(material, shader, renderer);
      Object.assign(shader.uniforms, this.uniforms);
      shader.vertexShader = this.patchVertexShader(shader.vertexShader);
    };
    material.customProgramCacheKey = () => `${previousKey.call(material)}|${this.cacheKey}`;
    material.needsUpdate = true;
    return material;
  }

  /** A MeshDepthMaterial (RGBA packing, as three.js's shadow maps use) that skins: customDepthMaterial. */
  depthMaterial(parameters = {}) {
    return this.patchMaterial(new MeshDepthMaterial({ depthPacking: RGBADepthPacking, ...parameters }));
  }

  /** A MeshDistanceMaterial (point-light shadows) that skins: customDistanceMaterial. */
  distanceMaterial(parameters = {}) {
    return this.patchMaterial(new MeshDistanceMaterial(parameters));
  }

  /**
   * The matrix of `bone` (name or index) of one instance at scene time `time`, on the CPU, for
   * gameplay: `instance` is its playback `{ clip, start, speed, loop }` (crowd.getPlayback's form)
   * and optionally its `matrix`; times `offset` (bone space) when given. As
   * bonevat.decode.bone_transform, from the loaded texture's texels (bonevat-sockets.js).
   */
  boneMatrixAt(instance, bone, time = this.time, offset = null, target = undefined) {
    return instanceBoneMatrix(this, instance, bone, time, offset, target);
  }

  /** A crowd of `count` instances (capacity instances allocated). See BonevatCrowd. */
  createCrowd(count = 1, options = {}) {
    return new BonevatCrowd(this, count, options);
  }
}

/**
 * A crowd: one InstancedMesh per primitive of the bake (source materials, patched), sharing one
 * per-instance playback attribute and one set of instance matrices. Frustum culling uses the
 * bake's per-clip bounds, not the bind pose.
 */
export class BonevatCrowd extends Group {
  constructor(bake, count = 1, { capacity, material, castShadow = true, receiveShadow = true } = {}) {
    super();
    this.bake = bake;
    this.capacity = Math.max(capacity ?? count, count, 1);
    this.name = `bonevat:${bake.meta.name}`;
    const data = new Float32Array(4 * this.capacity);
    for (let i = 0; i < this.capacity; i++) data.set(DEFAULT_PLAYBACK, 4 * i);
    this.playback = new InstancedBufferAttribute(data, 4);
    this.fade = new InstancedBufferAttribute(new Float32Array(4 * this.capacity), 4);
    this.fadeWeight = new InstancedBufferAttribute(new Float32Array(4 * this.capacity), 4);
    for (let i = 0; i < this.capacity; i++) {
      this.fade.array.set(DEFAULT_FADE, 4 * i);
      this.fadeWeight.array.set(NO_FADE, 4 * i);
    }
    this.fades = new Map(); // instance → { to, end, slot, space }
    this.meshes = bake.parts.map((part, k) => {
      const geometry = prepareGeometry(part.geometry, null);
      geometry.boundingBox = part.geometry.boundingBox;
      geometry.boundingSphere = part.geometry.boundingSphere;
      geometry.setAttribute("bv_playback", this.playback);
      geometry.setAttribute("bv_fade", this.fade);
      geometry.setAttribute("bv_fade_w", this.fadeWeight);
      const chosen = typeof material === "function" ? material(part, k) : material;
      const mat = chosen ? bake.patchMaterial(chosen) : part.material;
      const mesh = new InstancedMesh(geometry, mat, this.capacity);
      mesh.name = part.name;
      mesh.count = count;
      mesh.castShadow = castShadow;
      mesh.receiveShadow = receiveShadow;
      mesh.customDepthMaterial = bake.depthMaterial();
      mesh.customDistanceMaterial = bake.distanceMaterial();
      this.add(mesh);
      return mesh;
    });
  }

  /** Instances drawn (≤ capacity). */
  get count() {
    return this.meshes[0]?.count ?? 0;
  }

  set count(n) {
    if (n > this.capacity) throw new Error(`bonevat: count ${n} is over this crowd's capacity ${this.capacity}`);
    for (const m of this.meshes) {
      m.count = n;
      m.boundingSphere = null; // recomputed from the instances on the next cull
    }
  }

  /**
   * Instance i plays `clip` (name or index) from scene time `start`, at `speed`, looping or clamped.
   * A fade of the instance in progress is dropped.
   */
  setPlayback(i, { clip = 0, start = 0, speed = 1, loop = true } = {}) {
    this.playback.setXYZW(i, this.bake.clipIndex(clip), start, speed, loop ? 1 : 0);
    this.playback.needsUpdate = true;
    this._endFade(i);
  }

  /**
   * Cross-fade instance i from the clip it plays to `to` over `duration` seconds of scene time,
   * beginning at scene time `at` (default: bake.time). The incoming clip plays from scene time
   * `start` (default: `at`, its first frame as the fade begins) at `speed`, looping or clamped.
   *
   * space "joint" (default): each joint's parent-relative rotation is slerped and its translation
   * and scale lerped, the hierarchy composed, as an animation system blends — drawn by the bake's
   * pose pass, which crowd.update(renderer) runs each frame while some instance fades. space
   * "mesh": each bone's mesh-space pose is blended in the vertex shader (bv_skin_blend), no pass.
   * When the fade ends (crowd.update at or past at + duration) the instance plays `to` alone.
   * A fade in progress on the instance ends first (the instance then plays its incoming clip).
   * `bake`: the bake `to` names a clip of, when not this crowd's (refused: one pass reads one bone
   * texture; a skeleton of other bones or parents is refused as such).
   */
  crossFade(i, { to, duration, start, speed = 1, loop = true, space = "joint", at, bake } = {}) {
    if (!(Number.isFinite(duration) && duration > 0)) {
      throw new Error(`bonevat: crossFade duration must be a number of seconds > 0, not ${JSON.stringify(duration)}`);
    }
    const begin = at ?? this.bake.time;
    this._fade(i, { to, start: start ?? begin, speed, loop, space, bake }, begin, 1 / duration, 0, begin + duration);
  }

  /**
   * Hold instance i blended from the clip it plays into `to` at `weight` (0: the clip it plays, 1:
   * `to`) until setPlayback, crossFade or endFade; options as crossFade (`start` default 0).
   */
  holdBlend(i, { to, weight, start = 0, speed = 1, loop = true, space = "joint", bake } = {}) {
    if (!(typeof weight === "number" && weight >= 0 && weight <= 1)) {
      throw new Error(`bonevat: a blend weight is a number in [0, 1], not ${JSON.stringify(weight)}`);
    }
    this._fade(i, { to, start, speed, loop, space, bake }, 0, 0, weight, Infinity);
  }

  _fade(i, { to, start, speed, loop, space, bake }, at, rate, held, end) {
    if (!this.bake.fades) {
      throw new Error(`bonevat: bake "${this.bake.meta.name}" was loaded with fades: false; load it with fades to cross-fade`);
    }
    if (!Number.isInteger(i) || i < 0 || i >= this.capacity) {
      throw new Error(`bonevat: instance ${i} is not in this crowd (capacity ${this.capacity})`);
    }
    if (space !== "joint" && space !== "mesh") {
      throw new Error(`bonevat: a fade's space is "joint" or "mesh", not ${JSON.stringify(space)}`);
    }
    if (bake && bake !== this.bake) {
      if (!sameSkeleton(this.bake.meta, bake.meta)) {
        throw new Error(
          `bonevat: cannot fade bake "${this.bake.meta.name}" into bake "${bake.meta.name}": their skeletons differ (bone names or parents)`,
        );
      }
      throw new Error(
        `bonevat: clip ${JSON.stringify(to)} is in bake "${bake.meta.name}", not in this crowd's "${this.bake.meta.name}": bake both clips into one bake (bonevat combine) to fade between them`,
      );
    }
    if (!Number.isFinite(start) || !Number.isFinite(speed)) {
      throw new Error(`bonevat: a fade's start and speed are finite numbers (${start}, ${speed})`);
    }
    const clip = this.bake.clipIndex(to);
    if (this.fades.has(i)) this.endFade(i); // the instance plays the previous fade's incoming clip
    const from = [0, 1, 2, 3].map((k) => this.playback.array[4 * i + k]);
    const incoming = [clip, start, speed, loop ? 1 : 0];
    if (space === "mesh" && from[3] !== incoming[3]) {
      throw new Error("bonevat: a mesh-space fade plays both clips looping or both clamped (bv_skin_blend takes one loop flag)");
    }
    const slot = space === "joint" ? this.bake.poses.acquire({ crowd: this, instance: i }) : MESH_FADE;
    if (slot >= 0) this.bake.poses.write(slot, from, incoming, at, rate, held);
    this.fade.setXYZW(i, ...incoming);
    this.fadeWeight.setXYZW(i, at, rate, held, slot);
    this.fade.needsUpdate = true;
    this.fadeWeight.needsUpdate = true;
    this.fades.set(i, { to: incoming, end, slot, space });
  }

  /** End instance i's fade now: it plays the incoming clip alone (nothing when it does not fade). */
  endFade(i) {
    const fade = this.fades.get(i);
    if (!fade) return;
    const [clip, start, speed, loop] = fade.to;
    this.playback.setXYZW(i, clip, start, speed, loop);
    this.playback.needsUpdate = true;
    this._endFade(i);
  }

  _endFade(i) {
    const fade = this.fades.get(i);
    if (!fade) return;
    if (fade.slot >= 0) this.bake.poses.release(fade.slot);
    this.fades.delete(i);
    this.fade.setXYZW(i, ...DEFAULT_FADE);
    this.fadeWeight.setXYZW(i, ...NO_FADE);
    this.fade.needsUpdate = true;
    this.fadeWeight.needsUpdate = true;
  }

  /** The fade of instance i: { clip, start, speed, loop, end, space }, or null. */
  getFade(i) {
    const f = this.fades.get(i);
    if (!f) return null;
    return { clip: f.to[0], start: f.to[1], speed: f.to[2], loop: f.to[3] > 0.5, end: f.end, space: f.space };
  }

  /**
   * Call once a frame before renderer.render, after setting bake.time: ends the fades that are
   * over (their instances play the incoming clip) and, while some instance fades in joint space,
   * draws the bake's pose pass. Returns the number of instances still fading.
   */
  update(renderer) {
    const time = this.bake.time;
    for (const [i, fade] of this.fades) if (time >= fade.end) this.endFade(i);
    if (renderer && this._poses()) this.bake.poses.render(renderer);
    return this.fades.size;
  }

  _poses() {
    for (const fade of this.fades.values()) if (fade.slot >= 0) return true;
    return false;
  }

  getPlayback(i) {
    const p = this.playback;
    return { clip: p.getX(i), start: p.getY(i), speed: p.getZ(i), loop: p.getW(i) > 0.5 };
  }

  setMatrixAt(i, matrix) {
    for (const m of this.meshes) {
      m.setMatrixAt(i, matrix);
      m.instanceMatrix.needsUpdate = true;
      m.boundingSphere = null;
    }
  }

  getMatrixAt(i, matrix = new Matrix4()) {
    this.meshes[0].getMatrixAt(i, matrix);
    return matrix;
  }

  /**
   * Draw `propMesh` (its geometry and material, cloned) in every instance's `bone` (name or index,
   * bonevat.json's sockets.bones), placed by `offset` (a Matrix4 in the bone's space): one
   * InstancedMesh sharing this crowd's instance matrices and playback, its material running the
   * bake's bv_bone_transform. It is added to the crowd (it moves with it) and returned.
   */
  attach(propMesh, bone, offset = undefined) {
    const prop = attachProp(this, propMesh, bone, offset);
    this.add(prop);
    return prop;
  }

  /** Instance i's `bone` at scene time `time` (default the bake's clock), in the crowd's space, times `offset`. */
  boneMatrixAt(i, bone, time = this.bake.time, offset = null, target = undefined) {
    return crowdBoneMatrix(this, i, bone, time, offset, target);
  }

  dispose() {
    for (const i of [...this.fades.keys()]) this._endFade(i);
    for (const m of this.meshes) {
      m.geometry.dispose();
      m.customDepthMaterial.dispose();
      m.customDistanceMaterial.dispose();
      m.dispose();
    }
  }
}

// --- joint-space cross-fades: the pose pass ---
// The joint-space cross-fade on WebGL2: a pose pass drawn into a float render target.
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
    mat4 bind = bv_table_matrix(b, 1);
    mat4 ga = bv_delta(clip_a, t_a, loop_a, b) * bind;
    mat4 gb = bv_delta(clip_b, t_b, loop_b, b) * bind;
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
 * GLSL for a fading instance's vertex shader, after the bake's library (bv_pose declared before it):
 * skin from the slot's pose row (the pass's target) with the same per-influence skinning as bv_skin.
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
// Texel k of the four influences' bones in a slot's pose row (column i: influence i's).
mat4 bv_pose_texels(int slot, ivec4 bones, int k, vec4 none) {
    mat4 m = mat4(none, none, none, none);
    BV_UNROLL for (int i = 0; i < BV_INFLUENCES; ++i) {
        m[i] = texelFetch(bv_pose, ivec2(bones[i] * BV_TEXELS_PER_BONE + k, slot), 0);
    }
    return m;
}

// Skin one vertex from the pose row of slot \`slot\` (a joint-space cross-fade, blended by the pose pass),
// as the library's own bv_skin_pose (a bake's bonevat.glsl specialised with its joint-draw part).
void bv_skin_pose(vec3 position, vec3 normal, vec3 tangent, vec4 color, vec2 uv1, vec2 uv2, int slot,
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
    if (!renderer.extensions.has("EXT_color_buffer_float")) {
      throw new Error("bonevat: joint-space fades draw into a float32 target: this WebGL2 context has no EXT_color_buffer_float (use space: \"mesh\")");
    }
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

/** The schemas of bonevat.json this module reads: bonevat/2 and the bonevat/1 it extends. */
export const SCHEMAS = ["bonevat/1", "bonevat/2"];

/**
 * Throw one line naming `where` unless `meta` is a bonevat.json of a schema in SCHEMAS. A bonevat/1
 * bake reads as bonevat/2: every key this module uses means the same in both (bonevat/2 made
 * required what later bonevat/1 bakes already wrote).
 */
export function checkSchema(meta, where = "bonevat.json") {
  const found = meta !== null && typeof meta === "object" && !Array.isArray(meta) ? meta.schema : undefined;
  if (!SCHEMAS.includes(found)) {
    let shown = found === undefined ? "none" : JSON.stringify(found) ?? String(found);
    if (shown.length > 60) shown = `${shown.slice(0, 57)}...`;
    throw new Error(`bonevat: ${where} has schema ${shown}; this module reads ${SCHEMAS.join(" and ")}`);
  }
  return meta;
}

/**
 * Load a bake folder written by `bonevat bake`: bonevat.json, the bone texture (HalfFloatType or
 * FloatType as the bake's precision says, nearest, no mipmaps), the bake's GLSL and the encoded GLB.
 *
 * options: interpolate (default true: blend neighbouring frames), rowOriginTop ("auto": read from
 * the texture's pivot row, else EXRLoader's bottom-up order), fades (default true: materials carry
 * crossFade's mesh- and joint-space paths beside bv_skin; false: bv_skin alone, crossFade's
 * instances draw unfaded), manager (a THREE.LoadingManager), fetch (a fetch function, default
 * globalThis.fetch).
 */
export async function loadBake(url, { interpolate = true, rowOriginTop = "auto", fades = true, manager, fetch: get } = {}) {
  const doFetch = get ?? globalThis.fetch.bind(globalThis);
  const text = async (file) => {
    const response = await doFetch(joinUrl(url, file));
    if (!response.ok) throw new Error(`bonevat: ${joinUrl(url, file)}: HTTP ${response.status}`);
    return response.text();
  };
  const meta = JSON.parse(await text("bonevat.json"));
  checkSchema(meta, joinUrl(url, "bonevat.json"));
  if (!meta.shaders?.glsl) {
    throw new Error(`bonevat: bake "${meta.name}" (mode ${meta.mode}) ships no GLSL; vertex-VAT bakes are not played by this module`);
  }
  const [glsl, texture, gltf] = await Promise.all([
    text(`${meta.shaders.folder}/${meta.shaders.glsl}`),
    new EXRLoader(manager)
      .setDataType(meta.precision === "float" ? FloatType : HalfFloatType)
      .loadAsync(joinUrl(url, meta.texture.file)),
    new GLTFLoader(manager).loadAsync(joinUrl(url, meta.meshes.file)),
  ]);
  texture.minFilter = NearestFilter;
  texture.magFilter = NearestFilter;
  texture.generateMipmaps = false;
  texture.flipY = false;
  texture.colorSpace = NoColorSpace;
  texture.needsUpdate = true;
  if (texture.image.width !== meta.texture.width || texture.image.height !== meta.texture.height) {
    throw new Error(`bonevat: ${meta.texture.file} is ${texture.image.width}×${texture.image.height}, the metadata says ${meta.texture.width}×${meta.texture.height}`);
  }
  let top = rowOriginTop === "auto" ? detectRowOriginTop(meta, texture) : Boolean(rowOriginTop);
  if (!top && !glsl.includes("BV_ROW_ORIGIN_TOP")) {
    // a bake from a bonevat whose shaders read rows top-down only: turn the texture over instead
    flipRows(texture);
    top = true;
  }
  const parts = [];
  const nodes = gltf.parser.json.nodes ?? [];
  const items = meta.meshes.items;
  let itemIndex = 0;
  for (const node of nodes) {
    if (node.mesh === undefined) continue;
    const object = await gltf.parser.getDependency("mesh", node.mesh);
    const prims = object.isMesh ? [object] : object.children.filter((c) => c.isMesh);
    const item = items[itemIndex++] ?? { name: node.name, bounds: [] };
    const bounds = clipBounds(item);
    for (const prim of prims) {
      const material = prim.material.clone();
      parts.push({ name: item.name, item, geometry: prepareGeometry(prim.geometry, bounds), material });
    }
  }
  const bake = new BonevatBake({ url, meta, texture, glsl, parts, interpolate, rowOriginTop: top, fades });
  for (const part of parts) bake.patchMaterial(part.material);
  return bake;
}

/** One call: load a bake and return a crowd of `count` instances (options as loadBake and BonevatCrowd). */
export async function loadBonevat(url, options = {}) {
  const { count = 1, capacity, material, castShadow, receiveShadow, ...loadOptions } = options;
  const bake = await loadBake(url, loadOptions);
  return bake.createCrowd(count, { capacity, material, castShadow, receiveShadow });
}

const CAPTURE_WIDTH = 1024;

// A patched material rewritten to write each vertex's skinned object-space position (three.js's
// `transformed`, after bonevat) into one texel of a float target: vertex v of case c at texel
// (v mod W, c * rows + v div W). The material's own shading is kept in the program but unused.
function captureMaterial(material, rows, cases) {
  const base = material.onBeforeCompile;
  const baseKey = material.customProgramCacheKey;
  material.onBeforeCompile = (shader, renderer) => {
    base.call(material, shader, renderer);
    const vs = shader.vertexShader;
    const main = vs.indexOf("void main() {");
    const end = vs.lastIndexOf("}");
    shader.vertexShader =
      vs.slice(0, main) +
      "flat out vec3 bv_capture;\n" +
      vs.slice(main, end) +
      `  bv_capture = transformed;
  vec2 bv_px = vec2(float(gl_VertexID % ${CAPTURE_WIDTH}), float(gl_InstanceID * ${rows} + gl_VertexID / ${CAPTURE_WIDTH})) + 0.5;
  gl_Position = vec4(bv_px / vec2(${CAPTURE_WIDTH}.0, ${rows * cases}.0) * 2.0 - 1.0, 0.0, 1.0);
  gl_PointSize = 1.0;
}
`;
    const fs = shader.fragmentShader;
    const fmain = fs.indexOf("void main() {");
    const fend = fs.lastIndexOf("}");
    shader.fragmentShader =
      fs.slice(0, fmain) + "flat in vec3 bv_capture;\n" + fs.slice(fmain, fend) + "  gl_FragColor = vec4(bv_capture, 1.0);\n}\n";
  };
  material.customProgramCacheKey = () => `${baseKey.call(material)}|capture:${rows}:${cases}`;
  material.depthTest = false;
  material.depthWrite = false;
  material.blending = NoBlending;
  material.needsUpdate = true;
  return material;
}

/**
 * Read back what the GPU computes: the skinned object-space positions of every vertex of every
 * part, for each case {clip, t, loop} (t: clip-local seconds), drawn through a material patched
 * for this bake (`makeMaterial`, default MeshBasicMaterial) as one point per vertex into a float
 * render target. Returns [{ name, count, positions: Float32Array(cases × count × 3) }] in
 * `bonevat eval`'s vertex order; compare with `bonevat eval OUT --clip C --time t`.
 *
 * A case with `to` is a blend held at weight `w` from clip `clip` at t into clip `to` at `tTo`
 * (`loopTo`, default `loop`), in `space` "joint" (through the bake's pose pass) or "mesh".
 */
export function readSkinnedPositions(renderer, bake, cases, makeMaterial = basicMaterial) {
  const previousTime = bake.time;
  bake.time = 0; // each case's start is -t: clip time = (0 - start) * 1 = t
  const playback = new Float32Array(4 * cases.length);
  const fade = new Float32Array(4 * cases.length);
  const fadeWeight = new Float32Array(4 * cases.length);
  const slots = [];
  try {
    cases.forEach((c, i) => {
      const from = [bake.clipIndex(c.clip ?? 0), -(c.t ?? 0), 1, c.loop === false ? 0 : 1];
      playback.set(from, 4 * i);
      fade.set(DEFAULT_FADE, 4 * i);
      fadeWeight.set(NO_FADE, 4 * i);
      if (c.to === undefined) return;
      const w = c.w;
      if (!(typeof w === "number" && w >= 0 && w <= 1)) {
        throw new Error(`bonevat: a blend weight is a number in [0, 1], not ${JSON.stringify(w)}`);
      }
      const loopTo = c.loopTo ?? c.loop;
      const incoming = [bake.clipIndex(c.to), -(c.tTo ?? 0), 1, loopTo === false ? 0 : 1];
      let code = MESH_FADE;
      if ((c.space ?? "joint") === "joint") {
        code = bake.poses.acquire({ readback: i });
        slots.push(code);
        bake.poses.write(code, from, incoming, 0, 0, w);
      }
      fade.set(incoming, 4 * i);
      fadeWeight.set([0, 0, w, code], 4 * i);
    });
    if (slots.length) bake.poses.render(renderer);
    return capturePositions(renderer, bake, { playback, fade, fadeWeight, count: cases.length }, makeMaterial);
  } finally {
    for (const slot of slots) bake.poses.release(slot);
    bake.time = previousTime;
  }
}

/**
 * The skinned object-space positions of a crowd's first `count` instances (default crowd.count) at
 * the bake's current time, after crowd.update(renderer): fades, held blends and plain playback as
 * the crowd draws them. Returns readSkinnedPositions' parts (instance-major).
 */
export function readCrowdPositions(renderer, crowd, count = crowd.count, makeMaterial = basicMaterial) {
  crowd.update(renderer);
  const slice = (a) => a.array.slice(0, 4 * count);
  const attributes = { playback: slice(crowd.playback), fade: slice(crowd.fade), fadeWeight: slice(crowd.fadeWeight), count };
  return capturePositions(renderer, crowd.bake, attributes, makeMaterial);
}

const basicMaterial = () => new MeshBasicMaterial();

// The capture materials of a bake, per material maker and shape: kept, so that repeated readbacks
// of one shape reuse their programs (three.js drops a program with its last material).
const captureMaterials = new WeakMap(); // bake → Map(maker → Map(key → material))

function captureMaterialFor(bake, makeMaterial, rows, instances) {
  if (!captureMaterials.has(bake)) captureMaterials.set(bake, new Map());
  const byMaker = captureMaterials.get(bake);
  if (!byMaker.has(makeMaterial)) byMaker.set(makeMaterial, new Map());
  const cache = byMaker.get(makeMaterial);
  const key = `${rows}:${instances}`;
  if (!cache.has(key)) cache.set(key, captureMaterial(bake.patchMaterial(makeMaterial()), rows, instances));
  return cache.get(key);
}

// One point per vertex per instance of every part into a float target, the instances' per-instance
// attributes as given; the positions read back.
function capturePositions(renderer, bake, { playback, fade, fadeWeight, count: instances }, makeMaterial) {
  const scene = new Scene();
  const camera = new OrthographicCamera();
  const out = [];
  const previousTarget = renderer.getRenderTarget();
  for (const part of bake.parts) {
    const count = part.geometry.attributes.position.count;
    const rows = Math.ceil(count / CAPTURE_WIDTH);
    const geometry = new InstancedBufferGeometry();
    for (const [name, attr] of Object.entries(part.geometry.attributes)) geometry.setAttribute(name, attr);
    geometry.setAttribute("bv_playback", new InstancedBufferAttribute(playback, 4));
    geometry.setAttribute("bv_fade", new InstancedBufferAttribute(fade, 4));
    geometry.setAttribute("bv_fade_w", new InstancedBufferAttribute(fadeWeight, 4));
    geometry.instanceCount = instances;
    const material = captureMaterialFor(bake, makeMaterial, rows, instances);
    if (material.isMeshDistanceMaterial) {
      // three.js binds a distance material's light in its shadow pass only: give it one here
      renderer.properties.get(material).light = new PointLight();
    }
    const points = new Points(geometry, material);
    points.frustumCulled = false;
    scene.add(points);
    const target = new WebGLRenderTarget(CAPTURE_WIDTH, rows * instances, {
      type: FloatType,
      format: RGBAFormat,
      minFilter: NearestFilter,
      magFilter: NearestFilter,
      depthBuffer: false,
    });
    renderer.setRenderTarget(target);
    renderer.clear();
    renderer.render(scene, camera);
    const pixels = new Float32Array(4 * CAPTURE_WIDTH * rows * instances);
    renderer.readRenderTargetPixels(target, 0, 0, CAPTURE_WIDTH, rows * instances, pixels);
    scene.remove(points);
    const positions = new Float32Array(instances * count * 3);
    for (let c = 0; c < instances; c++) {
      for (let v = 0; v < count; v++) {
        const src = 4 * (c * rows * CAPTURE_WIDTH + v);
        positions.set(pixels.subarray(src, src + 3), 3 * (c * count + v));
      }
    }
    out.push({ name: part.name, count, positions });
    target.dispose();
    geometry.dispose();
  }
  renderer.setRenderTarget(previousTarget);
  return out;
}
