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
  BufferGeometry,
  DataUtils,
  FloatType,
  Group,
  HalfFloatType,
  InstancedBufferAttribute,
  InstancedBufferGeometry,
  InstancedMesh,
  Matrix4,
  MeshBasicMaterial,
  MeshDepthMaterial,
  MeshDistanceMaterial,
  NearestFilter,
  NoBlending,
  NoColorSpace,
  OrthographicCamera,
  Points,
  PointLight,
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

// three.js's EXRLoader stores the EXR's scanlines bottom-up (texel row 0 = the last scanline,
// examples/jsm/loaders/EXRLoader.js: outLineOffset = (height - 1 - line) * outLineWidth);
// bonevat's texture rows count from the first scanline, so the shaders flip (BV_ROW_ORIGIN_TOP 0).
export const EXR_LOADER_ROW_ORIGIN_TOP = false;

const patched = new WeakMap(); // material → the cache key of the bake it skins with (clones are not)

/** The clip table of a bake's metadata: [{ name, index, frames, rate, duration, period, closed }]. */
export function clipTable(meta) {
  return meta.clips.map((c, index) => ({
    name: c.name,
    index,
    frames: c.frames,
    rate: c.rate,
    duration: c.duration,
    period: c.loop_period,
    closed: c.closed,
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
  constructor({ url, meta, texture, glsl, parts, interpolate = true, rowOriginTop }) {
    this.url = url;
    this.meta = meta;
    this.texture = texture;
    this.glsl = glsl;
    this.parts = parts; // [{ name, item, geometry, material }]
    this.interpolate = interpolate;
    this.rowOriginTop = rowOriginTop;
    this.clips = clipTable(meta);
    this.uniforms = { bv_bones: { value: texture }, bv_time: { value: 0 } };
    this.wide = meta.meshes.influences.layout === "wide11";
    // three.js caches programs by onBeforeCompile's source text, the same for every bake: the key
    // tells bakes (their GLSL: clip table, layout) and options apart.
    this.cacheKey = `bonevat:${hashText(glsl)}:${interpolate ? 1 : 0}:${rowOriginTop ? 1 : 0}`;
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

  /** GLSL spliced after three.js's <common> chunk: declarations and the bake's library. */
  parsVertex() {
    return [
      "#define BONEVAT 1",
      `#define BV_INTERPOLATE ${this.interpolate ? 1 : 0}`,
      `#define BV_ROW_ORIGIN_TOP ${this.rowOriginTop ? 1 : 0}`,
      "uniform highp sampler2D bv_bones;",
      "uniform float bv_time;",
      "attribute vec4 bv_playback;",
      "attribute vec4 bv_color;",
      "attribute vec2 bv_uv1;",
      this.wide ? "attribute vec2 bv_uv2;" : "",
      this.glsl,
      "",
    ].join("\n");
  }

  /** GLSL run first in main(): skin position, normal and tangent once. */
  skinVertex() {
    return [
      "vec3 bv_position, bv_normal, bv_tangent;",
      "{",
      "#ifdef USE_TANGENT",
      "  vec3 bv_tangent_in = tangent.xyz;",
      "#else",
      "  vec3 bv_tangent_in = vec3(1.0, 0.0, 0.0);",
      "#endif",
      `  vec2 bv_uv2_in = ${this.wide ? "bv_uv2" : "vec2(0.0)"};`,
      "  bv_skin(position, normal, bv_tangent_in, bv_color, bv_uv1, bv_uv2_in, int(bv_playback.x + 0.5),",
      "          bv_clip_time(bv_time, bv_playback.y, bv_playback.z), bv_playback.w > 0.5,",
      "          bv_position, bv_normal, bv_tangent);",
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
    material.defaultAttributeValues = { ...(material.defaultAttributeValues ?? {}), bv_playback: [...DEFAULT_PLAYBACK] };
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
    this.meshes = bake.parts.map((part, k) => {
      const geometry = prepareGeometry(part.geometry, null);
      geometry.boundingBox = part.geometry.boundingBox;
      geometry.boundingSphere = part.geometry.boundingSphere;
      geometry.setAttribute("bv_playback", this.playback);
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

  /** Instance i plays `clip` (name or index) from scene time `start`, at `speed`, looping or clamped. */
  setPlayback(i, { clip = 0, start = 0, speed = 1, loop = true } = {}) {
    this.playback.setXYZW(i, this.bake.clipIndex(clip), start, speed, loop ? 1 : 0);
    this.playback.needsUpdate = true;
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
    for (const m of this.meshes) {
      m.geometry.dispose();
      m.customDepthMaterial.dispose();
      m.customDistanceMaterial.dispose();
      m.dispose();
    }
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
 * the texture's pivot row, else EXRLoader's bottom-up order), manager (a THREE.LoadingManager),
 * fetch (a fetch function, default globalThis.fetch).
 */
export async function loadBake(url, { interpolate = true, rowOriginTop = "auto", manager, fetch: get } = {}) {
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
  const bake = new BonevatBake({ url, meta, texture, glsl, parts, interpolate, rowOriginTop: top });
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
 */
export function readSkinnedPositions(renderer, bake, cases, makeMaterial = () => new MeshBasicMaterial()) {
  const scene = new Scene();
  const camera = new OrthographicCamera();
  const out = [];
  const previousTarget = renderer.getRenderTarget();
  const previousTime = bake.time;
  for (const part of bake.parts) {
    const count = part.geometry.attributes.position.count;
    const rows = Math.ceil(count / CAPTURE_WIDTH);
    const geometry = new InstancedBufferGeometry();
    for (const [name, attr] of Object.entries(part.geometry.attributes)) geometry.setAttribute(name, attr);
    const playback = new Float32Array(4 * cases.length);
    cases.forEach((c, i) => playback.set([bake.clipIndex(c.clip ?? 0), -(c.t ?? 0), 1, c.loop === false ? 0 : 1], 4 * i));
    geometry.setAttribute("bv_playback", new InstancedBufferAttribute(playback, 4));
    geometry.instanceCount = cases.length;
    const material = captureMaterial(bake.patchMaterial(makeMaterial()), rows, cases.length);
    if (material.isMeshDistanceMaterial) {
      // three.js binds a distance material's light in its shadow pass only: give it one here
      renderer.properties.get(material).light = new PointLight();
    }
    const points = new Points(geometry, material);
    points.frustumCulled = false;
    scene.add(points);
    const target = new WebGLRenderTarget(CAPTURE_WIDTH, rows * cases.length, {
      type: FloatType,
      format: RGBAFormat,
      minFilter: NearestFilter,
      magFilter: NearestFilter,
      depthBuffer: false,
    });
    bake.time = 0; // each case's start is -t: clip time = (0 - start) * 1 = t
    renderer.setRenderTarget(target);
    renderer.clear();
    renderer.render(scene, camera);
    const pixels = new Float32Array(4 * CAPTURE_WIDTH * rows * cases.length);
    renderer.readRenderTargetPixels(target, 0, 0, CAPTURE_WIDTH, rows * cases.length, pixels);
    scene.remove(points);
    const positions = new Float32Array(cases.length * count * 3);
    for (let c = 0; c < cases.length; c++) {
      for (let v = 0; v < count; v++) {
        const src = 4 * (c * rows * CAPTURE_WIDTH + v);
        positions.set(pixels.subarray(src, src + 3), 3 * (c * count + v));
      }
    }
    out.push({ name: part.name, count, positions });
    target.dispose();
    geometry.dispose();
    material.dispose();
  }
  renderer.setRenderTarget(previousTarget);
  bake.time = previousTime;
  return out;
}
