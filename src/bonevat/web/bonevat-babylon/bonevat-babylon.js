// bonevat-babylon: play a bonevat bake (bone-level vertex animation texture) in Babylon.js.
//
//   import { loadBonevat } from "bonevat-babylon";
//   const crowd = await loadBonevat(scene, "./bakes/soldier/", { count: 1000 });
//   crowd.setPlayback(7, { clip: "Run", start: 0.3, speed: 1.2 });              // per instance, once
//   crowd.setPlayback(7, { clip: "Walk", start: now, fade: 0.4 });              // cross-fade from Run
//   crowd.setMatrixAt(7, BABYLON.Matrix.Translation(2, 0, 0));
//   scene.onBeforeRenderObservable.add(() => { crowd.time = performance.now() / 1000; });
//
// The skinning math is not in this file: it is the bake's own GLSL library (shaders/bonevat.glsl,
// specialised by `bonevat bake`) on Babylon's WebGL engines and its WGSL library
// (shaders/bonevat.wgsl) on Babylon's WebGPUEngine, fetched at load time and injected into the
// source materials through a MaterialPluginBase. This module only carries it across: attribute names, the row
// origin of Babylon's EXR loader, Babylon's shader preprocessor, thin instances, shadows, bounds.

import { Camera } from "@babylonjs/core/Cameras/camera.js";
import { VertexBuffer } from "@babylonjs/core/Buffers/buffer.js";
import { BoundingInfo } from "@babylonjs/core/Culling/boundingInfo.js";
import { Ray } from "@babylonjs/core/Culling/ray.js";
import { Constants } from "@babylonjs/core/Engines/constants.js";
import { LoadAssetContainerAsync } from "@babylonjs/core/Loading/sceneLoader.js";
import { Material } from "@babylonjs/core/Materials/material.js";
import { MaterialPluginBase } from "@babylonjs/core/Materials/materialPluginBase.js";
import { ShadowDepthWrapper } from "@babylonjs/core/Materials/shadowDepthWrapper.js";
import {
  EXROutputType,
  ExrLoaderGlobalConfiguration,
} from "@babylonjs/core/Materials/Textures/Loaders/EXR/exrLoader.configuration.js";
import { RenderTargetTexture } from "@babylonjs/core/Materials/Textures/renderTargetTexture.js";
import { Texture } from "@babylonjs/core/Materials/Textures/texture.js";
import { Color4 } from "@babylonjs/core/Maths/math.color.js";
import { Matrix, Quaternion, Vector3 } from "@babylonjs/core/Maths/math.vector.js";
import { Mesh } from "@babylonjs/core/Meshes/mesh.js";
import "@babylonjs/core/Meshes/thinInstanceMesh.js";
import { TransformNode } from "@babylonjs/core/Meshes/transformNode.js";
import "@babylonjs/loaders/glTF/2.0/glTFLoader.js";

export const VERSION = "0.1.0";

// The glTF attributes of an encoded mesh → the vertex buffer kinds Babylon's glTF loader gives
// them (@babylonjs/loaders glTF/2.0/glTFLoader: COLOR_0 → "color", TEXCOORD_1 → "uv2",
// TEXCOORD_2 → "uv3") → the kinds this module moves them to, so that Babylon neither multiplies
// the albedo by the skin weights (a "color" buffer switches on VERTEXCOLOR) nor reads bone indices
// as a second UV set (a "uv2" buffer switches on UV2 for lightmaps and detail maps).
export const ATTRIBUTES = Object.freeze({ color: "bv_color", uv2: "bv_uv1", uv3: "bv_uv2" });

// Per-instance playback, a vec4: clip index, start time (s), speed, loop (1) or clamp (0).
export const DEFAULT_PLAYBACK = Object.freeze([0, 0, 1, 1]);
// Per-instance cross-fade, a vec4: the clip faded from, its start and speed, and the fade's
// duration in scene seconds from the playback's start (0: no fade).
export const DEFAULT_FADE = Object.freeze([0, 0, 1, 0]);

// Babylon's EXR loader writes scanline y to texel row H - 1 - y (@babylonjs/core 9.37.1,
// Materials/Textures/Loaders/EXR/exrLoader.decoder.js, ScanData: outLineOffset = (height - 1 -
// trueY) * outLineWidth) and uploads with invertY = false (exrTextureLoader.js, loadData):
// bonevat's rows count from the first scanline, so the shaders flip (BV_ROW_ORIGIN_TOP 0).
export const EXR_LOADER_ROW_ORIGIN_TOP = false;

// Babylon's ZIP decompression of an EXR (what `bonevat bake` writes) loads fflate with a script
// tag from ExrLoaderGlobalConfiguration.FFLATEUrl, a CDN by default (exrLoader.decoder.js,
// CreateDecoderAsync; exrLoader.configuration.js). Every bake ships fflate beside this module.
export const FFLATE_FILE = "fflate.js";
const BABYLON_DEFAULT_FFLATE = /^https?:\/\/unpkg\.com\/fflate/;

const PLUGIN_NAME = "Bonevat";

// Babylon's ShaderLanguage enum (@babylonjs/core 9.37.1, Materials/shaderLanguage.js).
const GLSL = 0;
const WGSL = 1;

/**
 * The clip table of a bake's metadata: [{ name, index, frames, rate, duration, period, closed,
 * sections, keyRate }], as bonevat-three's; sections: the clip's [[K, F, m], ...]
 * (bonevat.json clips[].sections.runs) or null for evenly spaced frames, keyRate: their key
 * intervals per second. Playback needs neither: the bake's shaders carry the sections
 * (BV_SECTION_KEY, BV_SECTION) and map clip time to frames through them.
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

/** The schemas of bonevat.json this module reads. */
export const SCHEMAS = ["bonevat/1", "bonevat/2"];

/** Throw one line naming `where` unless `meta` is a bonevat.json of a schema in SCHEMAS. */
export function checkSchema(meta, where = "bonevat.json") {
  const found = meta !== null && typeof meta === "object" && !Array.isArray(meta) ? meta.schema : undefined;
  if (!SCHEMAS.includes(found)) {
    let shown = found === undefined ? "none" : JSON.stringify(found) ?? String(found);
    if (shown.length > 60) shown = `${shown.slice(0, 57)}...`;
    throw new Error(`bonevat: ${where} has schema ${shown}; this module reads ${SCHEMAS.join(" and ")}`);
  }
  return meta;
}

function joinUrl(base, file) {
  return base.endsWith("/") ? base + file : base + "/" + file;
}

function absoluteUrl(url) {
  return typeof location !== "undefined" ? new URL(url, location.href).href : url;
}

let nextBakeId = 1;

/**
 * Babylon's shader preprocessor (@babylonjs/core 9.37.1, Engines/Processors/shaderProcessor.js,
 * ExtractOperation) reads `#if NAME` as `#if defined(NAME)`, so `#if BV_INTERPOLATE` with
 * BV_INTERPOLATE 0 would be taken. The bake's library tests its switches that way (as C's
 * preprocessor reads it): write each such test as the comparison C means, `#if NAME != 0`.
 */
export function forBabylonPreprocessor(glsl) {
  return glsl.replace(/^(\s*)#if\s+([A-Za-z_]\w*)\s*(\/\/.*)?$/gm, "$1#if $2 != 0");
}

/**
 * The bake's WGSL library as Babylon's WGSL shader processor must see it: its line comments
 * dropped (the processor matches `uniform NAME: TYPE;`, `varying ...` and `var NAME: texture_...;`
 * anywhere in a line, @babylonjs/core 9.37.1 Engines/Processors/shaderCodeNode.js `process`, so
 * prose must not reach it) and its two switches set as consts, as the library declares them.
 */
export function wgslForBabylon(wgsl, { interpolate = true, rowOriginTop = false } = {}) {
  let code = wgsl.replace(/\/\/.*$/gm, "");
  for (const [name, value] of [
    ["BV_INTERPOLATE", interpolate],
    ["BV_ROW_ORIGIN_TOP", rowOriginTop],
  ]) {
    const decl = new RegExp(`^(\\s*const\\s+${name}\\s*:\\s*bool\\s*=\\s*)(true|false)\\s*;`, "m");
    if (!decl.test(code)) throw new Error(`bonevat: the bake's WGSL declares no ${name}`);
    code = code.replace(decl, `$1${value};`);
  }
  return code;
}

// Serialises EXR loads: Babylon's EXR loader reads its output type (half or float) from a global.
let exrQueue = Promise.resolve();

function loadExr(scene, url, precision) {
  const run = async () => {
    const previous = ExrLoaderGlobalConfiguration.DefaultOutputType;
    ExrLoaderGlobalConfiguration.DefaultOutputType =
      precision === "float" ? EXROutputType.Float : EXROutputType.HalfFloat;
    try {
      return await new Promise((resolve, reject) => {
        const texture = new Texture(
          url,
          scene,
          {
            noMipmap: true,
            invertY: false,
            samplingMode: Texture.NEAREST_SAMPLINGMODE,
            gammaSpace: false,
            onLoad: () => resolve(texture),
            onError: (message, exception) =>
              reject(new Error(`bonevat: ${url}: ${message ?? exception ?? "the EXR did not load"}`)),
          },
        );
      });
    } finally {
      ExrLoaderGlobalConfiguration.DefaultOutputType = previous;
    }
  };
  const result = exrQueue.then(run, run);
  exrQueue = result.catch(() => undefined);
  return result;
}

/**
 * The material plugin that skins with a bake: the bake's GLSL library and the per-instance
 * playback attributes declared, every vertex skinned before Babylon's world transform.
 */
export class BonevatMaterialPlugin extends MaterialPluginBase {
  constructor(material, bake, { capture = null } = {}) {
    // added to the material's plugins once the bake is known: the manager reads getCustomCode then
    super(material, PLUGIN_NAME, 50, {
      BONEVAT: false,
      BV_BAKE_ID: 0,
      BV_CAPTURE: false,
      BV_CAPTURE_ROWS: 0,
      BV_CAPTURE_CASES: 0,
    }, false);
    this.bake = bake;
    this.capture = capture; // { width, rows, cases }: readSkinnedPositions's point draw
    this.doNotSerialize = true;
    this.registerForExtraEvents = true;
    this._pluginManager._addPlugin(this);
    this._enable(true);
  }

  getClassName() {
    return "BonevatMaterialPlugin";
  }

  isCompatible(shaderLanguage) {
    // WGSL when the bake ships its WGSL library (the WebGPUEngine compiles materials from WGSL)
    return shaderLanguage === GLSL || (shaderLanguage === WGSL && this.bake.wgsl !== null);
  }

  isReadyForSubMesh() {
    return this.bake.texture.isReady();
  }

  prepareDefines(defines) {
    defines.BONEVAT = true;
    // Babylon keys its compiled effects by shader name and defines (ThinEngine.createEffect):
    // the bake's id tells apart programs that differ only in the library spliced in.
    defines.BV_BAKE_ID = this.bake.id;
    defines.BV_CAPTURE = this.capture !== null;
    // the capture's layout as defines too: one compiled effect per layout
    defines.BV_CAPTURE_ROWS = this.capture?.rows ?? 0;
    defines.BV_CAPTURE_CASES = this.capture?.cases ?? 0;
  }

  getAttributes(attributes) {
    attributes.push("bv_color", "bv_uv1", "bv_playback", "bv_fade");
    if (this.bake.wide) attributes.push("bv_uv2");
  }

  getSamplers(samplers) {
    samplers.push("bv_bones");
  }

  getUniforms() {
    return { externalUniforms: ["bv_time"] };
  }

  hardBindForSubMesh(_uniformBuffer, _scene, _engine, subMesh) {
    const effect = subMesh.effect;
    if (!effect) return;
    effect.setTexture("bv_bones", this.bake.texture);
    effect.setFloat("bv_time", this.bake.time);
  }

  getCustomCode(shaderType, shaderLanguage = GLSL) {
    if (shaderLanguage === WGSL) return this._customCodeWgsl(shaderType);
    if (shaderType === "vertex") {
      const code = {
        CUSTOM_VERTEX_DEFINITIONS: this.bake.vertexDefinitions() + (this.capture ? "flat out vec3 bv_captured;\n" : ""),
        CUSTOM_VERTEX_UPDATE_POSITION: this.bake.skinVertex(),
      };
      if (this.capture) code.CUSTOM_VERTEX_MAIN_END = captureVertex();
      return code;
    }
    if (shaderType === "fragment" && this.capture) {
      return {
        CUSTOM_FRAGMENT_DEFINITIONS: "flat in vec3 bv_captured;",
        CUSTOM_FRAGMENT_MAIN_END: "gl_FragColor = vec4(bv_captured, 1.0);",
      };
    }
    return null;
  }

  _customCodeWgsl(shaderType) {
    if (shaderType === "vertex") {
      const code = {
        CUSTOM_VERTEX_DEFINITIONS:
          this.bake.vertexDefinitionsWgsl() + (this.capture ? "flat varying bv_captured: vec3f;\n" : ""),
        CUSTOM_VERTEX_UPDATE_POSITION: this.bake.skinVertexWgsl(),
      };
      if (this.capture) code.CUSTOM_VERTEX_MAIN_END = captureVertexWgsl();
      return code;
    }
    if (shaderType === "fragment" && this.capture) {
      return {
        CUSTOM_FRAGMENT_DEFINITIONS: "flat varying bv_captured: vec3f;",
        CUSTOM_FRAGMENT_MAIN_END: "fragmentOutputs.color = vec4f(fragmentInputs.bv_captured, 1.0);",
      };
    }
    return null;
  }
}

/**
 * A loaded bake: metadata, bone texture (Babylon's EXR loader), the bake's GLSL, its parts (one
 * per glTF primitive, in `bonevat eval`'s order: glTF nodes in order, then primitives), the clip
 * table, and the scene time every patched material reads.
 */
export class BonevatBake {
  constructor({ scene, url, meta, texture, glsl, wgsl = null, parts, interpolate = true, rowOriginTop = false }) {
    this.scene = scene;
    this.url = url;
    this.meta = meta;
    this.texture = texture;
    this.glsl = glsl;
    this.wgsl = wgsl; // the bake's WGSL library, loaded when the scene's engine is a WebGPUEngine
    this.parts = parts; // [{ name, item, mesh (not in the scene), material }]
    this.interpolate = interpolate;
    this.rowOriginTop = rowOriginTop;
    this.clips = clipTable(meta);
    this.wide = meta.meshes.influences.layout === "wide11";
    this.id = nextBakeId++;
    /** Scene time in seconds; every instance's clip time is (time - start) * speed. */
    this.time = 0;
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

  /** GLSL at CUSTOM_VERTEX_DEFINITIONS: declarations and the bake's library. */
  vertexDefinitions() {
    return [
      "#ifdef BONEVAT",
      `#define BV_INTERPOLATE ${this.interpolate ? 1 : 0}`,
      `#define BV_ROW_ORIGIN_TOP ${this.rowOriginTop ? 1 : 0}`,
      "uniform highp sampler2D bv_bones;",
      "uniform float bv_time;",
      "attribute vec4 bv_color;",
      "attribute vec2 bv_uv1;",
      this.wide ? "attribute vec2 bv_uv2;" : "",
      "attribute vec4 bv_playback;",
      "attribute vec4 bv_fade;",
      forBabylonPreprocessor(this.glsl),
      "#endif",
      "",
    ].join("\n");
  }

  /** GLSL at CUSTOM_VERTEX_UPDATE_POSITION: positionUpdated, normalUpdated, tangentUpdated skinned. */
  skinVertex() {
    return [
      "#ifdef BONEVAT",
      "{",
      "#ifdef NORMAL",
      "  vec3 bv_normal_in = normalUpdated;",
      "#else",
      "  vec3 bv_normal_in = vec3(0.0, 1.0, 0.0);",
      "#endif",
      "#ifdef TANGENT",
      "  vec3 bv_tangent_in = tangentUpdated.xyz;",
      "#else",
      "  vec3 bv_tangent_in = vec3(1.0, 0.0, 0.0);",
      "#endif",
      `  vec2 bv_uv2_in = ${this.wide ? "bv_uv2" : "vec2(0.0)"};`,
      "  vec3 bv_p, bv_n, bv_t;",
      "  int bv_clip = int(bv_playback.x + 0.5);",
      "  float bv_t_clip = bv_clip_time(bv_time, bv_playback.y, bv_playback.z);",
      "  bool bv_loop = bv_playback.w > 0.5;",
      "  float bv_w = bv_fade.w > 0.0 ? clamp((bv_time - bv_playback.y) / bv_fade.w, 0.0, 1.0) : 1.0;",
      "  if (bv_w < 1.0) {",
      "    bv_skin_blend(positionUpdated, bv_normal_in, bv_tangent_in, bv_color, bv_uv1, bv_uv2_in,",
      "                  int(bv_fade.x + 0.5), bv_clip_time(bv_time, bv_fade.y, bv_fade.z), bv_clip, bv_t_clip,",
      "                  bv_w, bv_loop, bv_p, bv_n, bv_t);",
      "  } else {",
      "    bv_skin(positionUpdated, bv_normal_in, bv_tangent_in, bv_color, bv_uv1, bv_uv2_in, bv_clip, bv_t_clip,",
      "            bv_loop, bv_p, bv_n, bv_t);",
      "  }",
      "  positionUpdated = bv_p;",
      "#ifdef NORMAL",
      "  normalUpdated = bv_n;",
      "#endif",
      "#ifdef TANGENT",
      "  tangentUpdated.xyz = bv_t;",
      "#endif",
      "}",
      "#endif",
    ].join("\n");
  }

  /**
   * WGSL at CUSTOM_VERTEX_DEFINITIONS: the bone texture (bound with no sampler: the library reads
   * it with textureLoad), the scene time (Babylon's left-over uniform buffer, `uniforms.bv_time`),
   * the vertex inputs (`vertexInputs.bv_*`) and the bake's library.
   */
  vertexDefinitionsWgsl() {
    return [
      "#ifdef BONEVAT",
      "var bv_bones: texture_2d<f32>;",
      "uniform bv_time: f32;",
      "attribute bv_color: vec4f;",
      "attribute bv_uv1: vec2f;",
      this.wide ? "attribute bv_uv2: vec2f;" : "",
      "attribute bv_playback: vec4f;",
      "attribute bv_fade: vec4f;",
      wgslForBabylon(this.wgsl, { interpolate: this.interpolate, rowOriginTop: this.rowOriginTop }),
      "#endif",
      "",
    ].join("\n");
  }

  /** WGSL at CUSTOM_VERTEX_UPDATE_POSITION: what skinVertex does, through the library's BvSkinned. */
  skinVertexWgsl() {
    return [
      "#ifdef BONEVAT",
      "{",
      "#ifdef NORMAL",
      "  let bv_normal_in = normalUpdated;",
      "#else",
      "  let bv_normal_in = vec3f(0.0, 1.0, 0.0);",
      "#endif",
      "#ifdef TANGENT",
      "  let bv_tangent_in = tangentUpdated.xyz;",
      "#else",
      "  let bv_tangent_in = vec3f(1.0, 0.0, 0.0);",
      "#endif",
      `  let bv_uv2_in = ${this.wide ? "vertexInputs.bv_uv2" : "vec2f(0.0)"};`,
      "  let bv_pb = vertexInputs.bv_playback;",
      "  let bv_fd = vertexInputs.bv_fade;",
      "  let bv_clip = i32(bv_pb.x + 0.5);",
      "  let bv_t_clip = bv_clip_time(uniforms.bv_time, bv_pb.y, bv_pb.z);",
      "  let bv_loop = bv_pb.w > 0.5;",
      "  var bv_w = 1.0;",
      "  if (bv_fd.w > 0.0) {",
      "    bv_w = clamp((uniforms.bv_time - bv_pb.y) / bv_fd.w, 0.0, 1.0);",
      "  }",
      "  var bv_s: BvSkinned;",
      "  if (bv_w < 1.0) {",
      "    bv_s = bv_skin_blend(positionUpdated, bv_normal_in, bv_tangent_in, vertexInputs.bv_color, vertexInputs.bv_uv1,",
      "                         bv_uv2_in, i32(bv_fd.x + 0.5), bv_clip_time(uniforms.bv_time, bv_fd.y, bv_fd.z), bv_clip,",
      "                         bv_t_clip, bv_w, bv_loop);",
      "  } else {",
      "    bv_s = bv_skin(positionUpdated, bv_normal_in, bv_tangent_in, vertexInputs.bv_color, vertexInputs.bv_uv1,",
      "                   bv_uv2_in, bv_clip, bv_t_clip, bv_loop);",
      "  }",
      "  positionUpdated = bv_s.position;",
      "#ifdef NORMAL",
      "  normalUpdated = bv_s.normal;",
      "#endif",
      "#ifdef TANGENT",
      "  tangentUpdated = vec4f(bv_s.tangent, tangentUpdated.w);",
      "#endif",
      "}",
      "#endif",
    ].join("\n");
  }

  /**
   * Make a material skin with this bake (PBRMaterial, StandardMaterial, any material with
   * Babylon's plugin points). Returns the material; one already patched for another bake is
   * refused: clone it first.
   */
  patchMaterial(material, options = {}) {
    const existing = material.pluginManager?.getPlugin(PLUGIN_NAME);
    if (existing) {
      if (existing.bake === this && !options.capture) return material;
      throw new Error("bonevat: this material is already patched for a bake; patch a clone");
    }
    new BonevatMaterialPlugin(material, this, options);
    material.markAsDirty(Material.AllDirtyFlag);
    return material;
  }

  /** A crowd of `count` instances (capacity allocated). See BonevatCrowd. */
  createCrowd(count = 1, options = {}) {
    return new BonevatCrowd(this, count, options);
  }

  dispose() {
    for (const part of this.parts) {
      part.mesh.dispose(false, false);
      part.material?.dispose();
      part.source?.dispose();
    }
    this.texture.dispose();
  }
}

// The encoded skin's vertex data moved to this module's kinds (ATTRIBUTES), as float32: the
// UNORM8 COLOR_0 as Babylon's VertexBuffer.getFloatData converts it (c / 255, as a normalized
// attribute reads), the float TEXCOORD_n as stored.
function moveSkinAttributes(mesh) {
  for (const [kind, name] of Object.entries(ATTRIBUTES)) {
    const vb = mesh.getVertexBuffer(kind);
    if (!vb) continue;
    const data = vb.getFloatData(mesh.getTotalVertices(), true);
    mesh.setVerticesData(name, data, false, vb.getSize());
    mesh.removeVerticesData(kind);
  }
  mesh.hasVertexAlpha = false; // COLOR_0's alpha is a bone index, not opacity
  mesh.useVertexColors = false;
}

// Where Babylon's glTF loader took a mesh from: { node, primitive } from the JSON pointers it
// records (@babylonjs/loaders glTF/2.0/glTFLoader: AddPointerMetadata, "/nodes/N" on a node's
// object, "/meshes/M/primitives/P" on a primitive's mesh, a child of the node's when it has several).
function gltfPlace(mesh) {
  const pointers = (object) => (object?._internalMetadata ?? object?.metadata)?.gltf?.pointers ?? [];
  const primitive = pointers(mesh).map((p) => p.match(/^\/meshes\/\d+\/primitives\/(\d+)$/)).find(Boolean);
  const node = [...pointers(mesh), ...pointers(mesh.parent)].map((p) => p.match(/^\/nodes\/(\d+)$/)).find(Boolean);
  return primitive && node ? { node: Number(node[1]), primitive: Number(primitive[1]) } : null;
}

function clipBox(item) {
  const min = new Vector3(Infinity, Infinity, Infinity);
  const max = new Vector3(-Infinity, -Infinity, -Infinity);
  for (const b of item?.bounds ?? []) {
    min.minimizeInPlace(Vector3.FromArray(b.min));
    max.maximizeInPlace(Vector3.FromArray(b.max));
  }
  return min.x <= max.x ? { min, max } : null;
}

/**
 * Load a bake folder written by `bonevat bake`: bonevat.json, the bone texture through Babylon's
 * EXR loader (half or float as the bake's precision says, nearest, no mipmaps, fflate from the
 * bake's own shaders/ folder), the bake's GLSL, and the encoded GLB through Babylon's glTF loader.
 *
 * options: interpolate (default true: blend neighbouring frames), fetch (default globalThis.fetch).
 */
export async function loadBake(scene, url, { interpolate = true, fetch: get } = {}) {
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
  if (BABYLON_DEFAULT_FFLATE.test(ExrLoaderGlobalConfiguration.FFLATEUrl)) {
    ExrLoaderGlobalConfiguration.FFLATEUrl = absoluteUrl(joinUrl(url, `${meta.shaders.folder}/${FFLATE_FILE}`));
  }
  // Babylon's WebGPUEngine compiles the built-in materials from WGSL (material.shaderLanguage)
  const webgpu = Boolean(scene.getEngine().isWebGPU);
  if (webgpu && !meta.shaders.wgsl) {
    throw new Error(`bonevat: bake "${meta.name}" ships no WGSL; Babylon's WebGPUEngine needs shaders/bonevat.wgsl`);
  }
  const [glsl, wgsl, texture, container] = await Promise.all([
    text(`${meta.shaders.folder}/${meta.shaders.glsl}`),
    webgpu ? text(`${meta.shaders.folder}/${meta.shaders.wgsl}`) : null,
    loadExr(scene, absoluteUrl(joinUrl(url, meta.texture.file)), meta.precision),
    LoadAssetContainerAsync(absoluteUrl(joinUrl(url, meta.meshes.file)), scene, { pluginExtension: ".glb" }),
  ]);
  const size = texture.getSize();
  if (size.width !== meta.texture.width || size.height !== meta.texture.height) {
    throw new Error(`bonevat: ${meta.texture.file} is ${size.width}×${size.height}, the metadata says ${meta.texture.width}×${meta.texture.height}`);
  }
  texture.wrapU = Texture.CLAMP_ADDRESSMODE;
  texture.wrapV = Texture.CLAMP_ADDRESSMODE;
  // the glTF nodes in file order, each node's primitives in order: `bonevat eval`'s vertex order
  const parts = [];
  const items = meta.meshes.items;
  let itemIndex = 0;
  const nodeMeshes = new Map();
  for (const m of container.meshes) {
    const at = gltfPlace(m);
    if (at === null || !m.getTotalVertices()) continue;
    if (!nodeMeshes.has(at.node)) nodeMeshes.set(at.node, []);
    nodeMeshes.get(at.node).push({ mesh: m, primitive: at.primitive });
  }
  for (const index of [...nodeMeshes.keys()].sort((a, b) => a - b)) {
    const item = items[itemIndex++] ?? { name: `node ${index}`, bounds: [] };
    for (const { mesh: m } of nodeMeshes.get(index).sort((a, b) => a.primitive - b.primitive)) {
      m.setParent(null);
      m.position.setAll(0);
      m.rotationQuaternion = Quaternion.Identity();
      m.scaling.setAll(1);
      moveSkinAttributes(m);
      parts.push({ name: item.name, item, mesh: m, source: m.material ?? null, material: null, box: clipBox(item) });
    }
  }
  for (const m of container.meshes) if (!parts.some((p) => p.mesh === m)) m.dispose();
  for (const n of container.transformNodes) n.dispose();
  const bake = new BonevatBake({
    scene,
    url,
    meta,
    texture,
    glsl,
    wgsl,
    parts,
    interpolate,
    rowOriginTop: EXR_LOADER_ROW_ORIGIN_TOP,
  });
  for (const part of parts) {
    // the glTF material kept as loaded (readSkinnedPositions clones it), a patched clone drawn
    if (part.source) part.material = bake.patchMaterial(part.source.clone(`${part.source.name} (bonevat)`));
  }
  return bake;
}

/**
 * A crowd: one Babylon mesh per part of the bake, drawn as thin instances (one draw call per part
 * for every instance), the source materials patched, a per-instance playback and fade attribute,
 * shadows through a ShadowDepthWrapper (the same skinning), bounds from the bake's per-clip boxes.
 *
 * Thin instances, not InstancedMesh: an InstancedMesh is a scene node per instance, whose world
 * matrix and culling Babylon evaluates on the CPU every frame; thin instances are one buffer of
 * matrices and one of playback, touched only when a user changes them — the CPU does nothing per
 * character per frame, which is the point of a bone texture.
 */
export class BonevatCrowd {
  constructor(bake, count = 1, { capacity, material, receiveShadows = true, name } = {}) {
    this.bake = bake;
    this.capacity = Math.max(capacity ?? count, count, 1);
    const scene = bake.scene;
    this.root = new TransformNode(name ?? `bonevat:${bake.meta.name}`, scene);
    // glTF is right-handed: in a left-handed scene, the conversion Babylon's glTF loader gives
    // its __root__ node (a half turn about Y, z mirrored: x negated), applied before each
    // instance's matrix (setMatrixAt conjugates by it).
    this.handedness = scene.useRightHandedSystem ? null : Matrix.Scaling(-1, 1, 1);
    if (this.handedness) this.root.scaling = new Vector3(-1, 1, 1);
    this.matrices = new Float32Array(16 * this.capacity);
    this.playback = new Float32Array(4 * this.capacity);
    this.fade = new Float32Array(4 * this.capacity);
    for (let i = 0; i < this.capacity; i++) {
      Matrix.IdentityReadOnly.copyToArray(this.matrices, 16 * i);
      this.playback.set(DEFAULT_PLAYBACK, 4 * i);
      this.fade.set(DEFAULT_FADE, 4 * i);
    }
    this._count = count;
    // instance buffers changed since the last frame: uploaded once, whole, before the scene's
    // render targets and cameras draw (setting N instances one by one costs N writes, not N uploads)
    this._dirty = new Set();
    this._flusher = scene.onBeforeRenderTargetsRenderObservable.add(() => this.flush());
    this.meshes = bake.parts.map((part, k) => {
      const mesh = new Mesh(part.mesh.name, scene, { parent: this.root, source: part.mesh });
      mesh.setParent(this.root);
      const chosen = typeof material === "function" ? material(part, k) : material;
      mesh.material = chosen ? bake.patchMaterial(chosen) : part.material;
      if (mesh.material) {
        mesh.material.shadowDepthWrapper ??= new ShadowDepthWrapper(mesh.material, scene);
      }
      mesh.receiveShadows = receiveShadows;
      mesh.hasVertexAlpha = false;
      mesh.useVertexColors = false;
      if (part.box) {
        // before the first thin-instance refresh, which takes its corners from these bounds (and
        // from the bind pose's when rawBoundingInfo is unset): Mesh.thinInstanceRefreshBoundingInfo
        mesh.rawBoundingInfo = new BoundingInfo(part.box.min, part.box.max);
        mesh.setBoundingInfo(new BoundingInfo(part.box.min, part.box.max));
      }
      mesh.thinInstanceSetBuffer("matrix", this.matrices, 16, false);
      mesh.thinInstanceSetBuffer("bv_playback", this.playback, 4, false);
      mesh.thinInstanceSetBuffer("bv_fade", this.fade, 4, false);
      mesh.thinInstanceCount = count;
      mesh.thinInstanceRefreshBoundingInfo(false);
      return mesh;
    });
  }

  /** Scene time in seconds (the bake's: every crowd of one bake shares it). */
  get time() {
    return this.bake.time;
  }

  set time(t) {
    this.bake.time = t;
  }

  /** Instances drawn (≤ capacity). */
  get count() {
    return this._count;
  }

  set count(n) {
    if (n > this.capacity) throw new Error(`bonevat: count ${n} is over this crowd's capacity ${this.capacity}`);
    this._count = n;
    for (const m of this.meshes) {
      m.thinInstanceCount = n;
      m.thinInstanceRefreshBoundingInfo(false);
    }
  }

  /**
   * Instance i plays `clip` (name or index) from scene time `start`, at `speed`, looping or
   * clamped; with `fade` (seconds), it cross-fades from what it played until then, the two poses
   * blended per bone in mesh space (the bake's bv_skin_blend) over `fade` seconds from `start`.
   */
  setPlayback(i, { clip = 0, start = 0, speed = 1, loop = true, fade = 0 } = {}) {
    this._checkIndex(i);
    if (fade > 0) {
      const [fromClip, fromStart, fromSpeed] = this.playback.subarray(4 * i, 4 * i + 3);
      this.fade.set([fromClip, fromStart, fromSpeed, fade], 4 * i);
    } else {
      this.fade.set(DEFAULT_FADE, 4 * i);
    }
    this.playback.set([this.bake.clipIndex(clip), start, speed, loop ? 1 : 0], 4 * i);
    this._dirty.add("bv_playback").add("bv_fade");
  }

  getPlayback(i) {
    const p = this.playback.subarray(4 * i, 4 * i + 4);
    const f = this.fade.subarray(4 * i, 4 * i + 4);
    return { clip: p[0], start: p[1], speed: p[2], loop: p[3] > 0.5, fade: f[3], from: f[3] > 0 ? f[0] : null };
  }

  /** Instance i's transform in the scene (a Babylon Matrix). */
  setMatrixAt(i, matrix) {
    this._checkIndex(i);
    const stored = this.handedness ? this.handedness.multiply(matrix).multiply(this.handedness) : matrix;
    stored.copyToArray(this.matrices, 16 * i);
    this._dirty.add("matrix");
  }

  /**
   * Upload the instance buffers changed by setPlayback / setMatrixAt and, after a matrix changed,
   * refresh the parts' bounds. The crowd calls it before every frame; call it yourself to read
   * the bounds (or run Babylon's own picking) before the next frame.
   */
  flush() {
    if (this._dirty.size === 0) return;
    for (const m of this.meshes) {
      for (const kind of this._dirty) m.thinInstanceBufferUpdated(kind);
      if (this._dirty.has("matrix")) m.thinInstanceRefreshBoundingInfo(false);
    }
    this._dirty.clear();
  }

  getMatrixAt(i, result = new Matrix()) {
    Matrix.FromArrayToRef(this.matrices, 16 * i, result);
    return this.handedness ? this.handedness.multiply(result).multiply(this.handedness) : result;
  }

  /** Add every part to a ShadowGenerator's render list (its depth pass skins as the materials do). */
  castShadows(shadowGenerator) {
    for (const m of this.meshes) shadowGenerator.addShadowCaster(m, false);
  }

  /**
   * The nearest instance whose per-clip bounds (the box every clip of the bake stays in, placed by
   * the instance's matrix) a scene-space Babylon Ray hits: { index, distance } or null.
   */
  pickInstance(ray) {
    let best = null;
    const inverse = new Matrix();
    const world = new Matrix();
    const boxes = this.bake.parts.map((p) => p.box).filter(Boolean);
    const rootWorld = this.root.computeWorldMatrix(true);
    for (let i = 0; i < this._count; i++) {
      Matrix.FromArrayToRef(this.matrices, 16 * i, world);
      world.multiplyToRef(rootWorld, world);
      world.invertToRef(inverse);
      const local = Ray.Transform(ray, inverse);
      for (const box of boxes) {
        if (!local.intersectsBoxMinMax(box.min, box.max)) continue;
        const d = boxDistance(local, box);
        const hit = Vector3.TransformCoordinates(local.origin.add(local.direction.scale(d)), world);
        const distance = Vector3.Distance(ray.origin, hit);
        if (best === null || distance < best.distance) best = { index: i, distance };
      }
    }
    return best;
  }

  _checkIndex(i) {
    if (!Number.isInteger(i) || i < 0 || i >= this.capacity) {
      throw new Error(`bonevat: instance ${i} is outside this crowd's capacity ${this.capacity}`);
    }
  }

  dispose() {
    this.bake.scene.onBeforeRenderTargetsRenderObservable.remove(this._flusher);
    for (const m of this.meshes) m.dispose(false, false);
    this.root.dispose();
  }
}

// The entry distance of a ray into an axis-aligned box (slab method), the ray's own units.
function boxDistance(ray, box) {
  let near = 0;
  for (const axis of ["x", "y", "z"]) {
    const o = ray.origin[axis];
    const d = ray.direction[axis];
    if (Math.abs(d) < 1e-12) continue;
    const a = (box.min[axis] - o) / d;
    const b = (box.max[axis] - o) / d;
    near = Math.max(near, Math.min(a, b));
  }
  return near;
}

/** One call: load a bake and return a crowd of `count` instances (options as loadBake and BonevatCrowd). */
export async function loadBonevat(scene, url, options = {}) {
  const { count = 1, capacity, material, receiveShadows, name, ...loadOptions } = options;
  const bake = await loadBake(scene, url, loadOptions);
  return bake.createCrowd(count, { capacity, material, receiveShadows, name });
}

const CAPTURE_WIDTH = 1024;
// A layer no camera sees by default (Babylon's cameras and meshes default to 0x0FFFFFFF).
const CAPTURE_LAYER = 0x10000000;

// readSkinnedPositions's vertex code: the skinned object-space position (positionUpdated, after
// bonevat) of vertex v of case c drawn as one point at texel (v mod W, c * rows + v div W).
function captureVertex() {
  const W = CAPTURE_WIDTH;
  return [
    "#ifdef BV_CAPTURE",
    "bv_captured = positionUpdated;",
    `vec2 bv_px = vec2(float(gl_VertexID % ${W}), float(gl_InstanceID * BV_CAPTURE_ROWS + gl_VertexID / ${W})) + 0.5;`,
    `gl_Position = vec4(bv_px / vec2(${W}.0, float(BV_CAPTURE_ROWS * BV_CAPTURE_CASES)) * 2.0 - 1.0, 0.0, 1.0);`,
    "gl_PointSize = 1.0;",
    "#endif",
  ].join("\n");
}

// The same in WGSL: Babylon's vertex main ends by scaling position.y by internals.yFactor_ (the
// render target's orientation, webgpuShaderProcessorsWGSL.pure.js finalizeShaders), as it does for
// its own shaders, so the point lands on the texel WebGL's would; WebGPU draws points 1 pixel wide.
function captureVertexWgsl() {
  const W = CAPTURE_WIDTH;
  return [
    "#ifdef BV_CAPTURE",
    "vertexOutputs.bv_captured = positionUpdated;",
    "{",
    "  let bv_v = i32(vertexInputs.vertexIndex);",
    "  let bv_i = i32(vertexInputs.instanceIndex);",
    `  let bv_px = vec2f(f32(bv_v % ${W}), f32(bv_i * BV_CAPTURE_ROWS + bv_v / ${W})) + 0.5;`,
    `  vertexOutputs.position = vec4f(bv_px / vec2f(${W}.0, f32(BV_CAPTURE_ROWS * BV_CAPTURE_CASES)) * 2.0 - 1.0, 0.0, 1.0);`,
    "}",
    "#endif",
  ].join("\n");
}

/**
 * Read back what the GPU computes: the skinned object-space positions of every vertex of every
 * part, for each case { clip, t, loop, from, tFrom, w } (t: clip-local seconds; with `from`, a
 * cross-fade from clip `from` at tFrom, weight w of the case's clip), drawn through a clone of
 * each part's material (or `makeMaterial(scene)`) patched for this bake, one point per vertex,
 * into a float render target. Returns [{ name, count, positions: Float32Array(cases × count × 3) }]
 * in `bonevat eval`'s vertex order.
 */
export async function readSkinnedPositions(bake, cases, makeMaterial = null) {
  const scene = bake.scene;
  const out = [];
  const previousTime = bake.time;
  for (const part of bake.parts) {
    const count = part.mesh.getTotalVertices();
    const rows = Math.ceil(count / CAPTURE_WIDTH);
    const material = makeMaterial ? makeMaterial(scene, part) : part.source.clone(`${part.source.name} (capture)`);
    if (material.pluginManager?.getPlugin(PLUGIN_NAME)) {
      throw new Error("bonevat: readSkinnedPositions patches its own material; pass an unpatched one");
    }
    new BonevatMaterialPlugin(material, bake, { capture: { width: CAPTURE_WIDTH, rows, cases: cases.length } });
    material.pointsCloud = true;
    material.disableDepthWrite = true;
    material.depthFunction = Constants.ALWAYS;
    material.backFaceCulling = false;
    material.alpha = 1;
    material.transparencyMode = Material.MATERIAL_OPAQUE;
    const mesh = new Mesh(`${part.name} (capture)`, scene, { source: part.mesh });
    mesh.material = material;
    mesh.alwaysSelectAsActiveMesh = true;
    mesh.layerMask = CAPTURE_LAYER; // drawn by the render target below, not by the scene's cameras
    const playback = new Float32Array(4 * cases.length);
    const fade = new Float32Array(4 * cases.length);
    const matrices = new Float32Array(16 * cases.length);
    cases.forEach((c, i) => {
      const t = c.t ?? 0;
      playback.set([bake.clipIndex(c.clip ?? 0), -t, 1, c.loop === false ? 0 : 1], 4 * i);
      if (c.from !== undefined && c.from !== null) {
        // at scene time 0 the fade weight is (0 - start) / duration = t / duration
        fade.set([bake.clipIndex(c.from), -(c.tFrom ?? 0), 1, t / c.w], 4 * i);
      } else {
        fade.set(DEFAULT_FADE, 4 * i);
      }
      Matrix.IdentityReadOnly.copyToArray(matrices, 16 * i);
    });
    mesh.thinInstanceSetBuffer("matrix", matrices, 16, true);
    mesh.thinInstanceSetBuffer("bv_playback", playback, 4, true);
    mesh.thinInstanceSetBuffer("bv_fade", fade, 4, true);
    const target = new RenderTargetTexture(
      `bonevat capture ${part.name}`,
      { width: CAPTURE_WIDTH, height: rows * cases.length },
      scene,
      {
        generateMipMaps: false,
        type: Constants.TEXTURETYPE_FLOAT,
        format: Constants.TEXTUREFORMAT_RGBA,
        samplingMode: Constants.TEXTURE_NEAREST_SAMPLINGMODE,
        generateDepthBuffer: false,
      },
    );
    target.renderList = [mesh];
    target.clearColor = new Color4(0, 0, 0, 0);
    const camera = new Camera(`bonevat capture ${part.name}`, Vector3.Zero(), scene, false);
    camera.layerMask = CAPTURE_LAYER;
    target.activeCamera = camera;
    target.forceLayerMaskCheck = true;
    bake.time = 0; // each case's start is -t: clip time = (0 - start) * 1 = t
    await new Promise((resolve, reject) => {
      const deadline = performance.now() + 60000;
      const poll = () => {
        if (target.isReadyForRendering() && material.isReady(mesh, true)) resolve();
        else if (performance.now() > deadline) reject(new Error(`bonevat: the capture material of ${part.name} never compiled`));
        else setTimeout(poll, 20);
      };
      poll();
    });
    target.render(false);
    const pixels = await target.readPixels(0, 0, null, true, false);
    const positions = new Float32Array(cases.length * count * 3);
    for (let c = 0; c < cases.length; c++) {
      for (let v = 0; v < count; v++) {
        const src = 4 * (c * rows * CAPTURE_WIDTH + v);
        positions.set(pixels.subarray(src, src + 3), 3 * (c * count + v));
      }
    }
    out.push({ name: part.name, count, positions });
    target.dispose();
    camera.dispose();
    mesh.dispose();
    material.dispose();
  }
  bake.time = previousTime;
  return out;
}
