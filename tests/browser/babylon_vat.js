// Babylon.js's own baked vertex animation (BakedVertexAnimationManager + VertexAnimationBaker) on a
// glTF character loaded by Babylon's glTF loader, and a readback of the positions its shaders skin:
// the side-by-side harness of tests/test_babylon_vat.py and bench/bench_babylon.py.
//
// Baking: VertexAnimationBaker.bakeVertexDataSync drives the skeleton with scene.beginAnimation(
// skeleton, f, f), which moves animations held by the skeleton's bones; the glTF loader puts a
// clip's animations on the joints' TransformNodes in an AnimationGroup instead. The baker is given
// a scene whose beginAnimation moves that group to frame f (frame f of the bake at the bake's rate)
// and whose render() is the real scene's, so the baker's own loop samples, reads
// skeleton.getTransformMatrices(mesh) and lays the frames out; the clips' rows are stacked.
//
// Readback: the mesh drawn as points through a StandardMaterial that keeps Babylon's VAT vertex
// code (BAKED_VERTEX_ANIMATION_TEXTURE) and a MaterialPluginBase that, at the end of main(), writes
// the skinned world position (worldPos) into a float render target, vertex i at texel i.
import { BakedVertexAnimationManager } from "@babylonjs/core/BakedVertexAnimation/bakedVertexAnimationManager.js";
import { VertexAnimationBaker } from "@babylonjs/core/BakedVertexAnimation/vertexAnimationBaker.js";
import { UniversalCamera } from "@babylonjs/core/Cameras/universalCamera.js";
import { Constants } from "@babylonjs/core/Engines/constants.js";
import { Engine } from "@babylonjs/core/Engines/engine.js";
import { ImportMeshAsync } from "@babylonjs/core/Loading/sceneLoader.js";
import { MaterialPluginBase } from "@babylonjs/core/Materials/materialPluginBase.js";
import { StandardMaterial } from "@babylonjs/core/Materials/standardMaterial.js";
import { RenderTargetTexture } from "@babylonjs/core/Materials/Textures/renderTargetTexture.js";
import { Color4 } from "@babylonjs/core/Maths/math.color.js";
import { Vector3 } from "@babylonjs/core/Maths/math.vector.js";
import "@babylonjs/core/Animations/animatable.js";
import "@babylonjs/core/Meshes/thinInstanceMesh.js";
import "@babylonjs/loaders/glTF/2.0/glTFLoader.js";
import { Scene } from "@babylonjs/core/scene.js";

export const READBACK_WIDTH = 256;

export function createScene(canvas) {
  const engine = new Engine(canvas, false, { preserveDrawingBuffer: true, stencil: false });
  const scene = new Scene(engine);
  scene.useRightHandedSystem = true; // glTF's axes: the loader adds no flipping root
  scene.clearColor = new Color4(0.1, 0.1, 0.12, 1);
  const camera = new UniversalCamera("camera", new Vector3(0, 1, 4), scene);
  camera.setTarget(new Vector3(0, 1, 0));
  return { engine, scene, camera };
}

/** The GLB through Babylon's glTF loader, no clip started: its skinned meshes and clips. */
export async function loadCharacter(scene, url) {
  const result = await ImportMeshAsync(url, scene, { pluginOptions: { gltf: { animationStartMode: 0 } } });
  const meshes = result.meshes.filter((m) => m.skeleton && m.getTotalVertices() > 0);
  for (const g of result.animationGroups) g.stop();
  return { meshes, groups: result.animationGroups, skeleton: meshes[0].skeleton };
}

/** The group playing the clip `name` (glTF animation name), else the index-th one. */
export function groupFor(character, name, index) {
  return character.groups.find((g) => g.name === name) ?? character.groups[index];
}

/**
 * Babylon's texture of `clips` ([{ name, index, rate, frames }]): frame k of a clip is its pose at
 * k / rate s. Returns { texture, rows: [{ name, start, end, rate }], bytes, width, height }.
 */
export function bakeBabylonVat(scene, character, clips, { half = false } = {}) {
  const mesh = character.meshes[0];
  const baker = new VertexAnimationBaker(scene, mesh);
  const parts = [];
  const rows = [];
  let row = 0;
  for (const clip of clips) {
    const group = groupFor(character, clip.name, clip.index);
    const perFrame = group.targetedAnimations[0]?.animation.framePerSecond ?? 60;
    group.start(false, 1, group.from, group.to);
    group.pause();
    const driven = {
      beginAnimation: (_skeleton, f) => group.goToFrame(group.from + (f * perFrame) / (clip.rate || 1)),
      render: () => scene.render(),
    };
    baker._scene = driven;
    parts.push(baker.bakeVertexDataSync([{ from: 0, to: clip.frames - 1 }], half));
    group.stop();
    rows.push({ name: clip.name, start: row, end: row + clip.frames - 1, rate: clip.rate });
    row += clip.frames;
  }
  baker._scene = scene;
  const total = parts.reduce((n, p) => n + p.length, 0);
  const data = half ? new Uint16Array(total) : new Float32Array(total);
  let at = 0;
  for (const p of parts) {
    data.set(p, at);
    at += p.length;
  }
  const texture = baker.textureFromBakedVertexData(data);
  const size = texture.getSize();
  return { texture, rows, bytes: data.byteLength, width: size.width, height: size.height, half };
}

class ReadbackPlugin extends MaterialPluginBase {
  constructor(material) {
    super(material, "BonevatReadback", 1000, { BV_READBACK: false });
    this._enable(true);
  }
  prepareDefines(defines) {
    defines.BV_READBACK = true;
  }
  getClassName() {
    return "BonevatReadbackPlugin";
  }
  getCustomCode(shaderType) {
    const w = READBACK_WIDTH.toFixed(1);
    if (shaderType === "vertex") {
      return {
        CUSTOM_VERTEX_DEFINITIONS: "varying vec3 vBvReadback;",
        CUSTOM_VERTEX_MAIN_END: `vBvReadback = worldPos.xyz;
          float bvI = float(gl_VertexID);
          float bvRow = floor(bvI / ${w});
          gl_Position = vec4((bvI - bvRow * ${w} + 0.5) / ${w} * 2.0 - 1.0,
                             (bvRow + 0.5) / bvReadbackRows * 2.0 - 1.0, 0.0, 1.0);
          gl_PointSize = 1.0;`,
      };
    }
    return {
      CUSTOM_FRAGMENT_DEFINITIONS: "varying vec3 vBvReadback;",
      CUSTOM_FRAGMENT_MAIN_END: "gl_FragColor = vec4(vBvReadback, 1.0);",
    };
  }
  getUniforms() {
    return { ubo: [{ name: "bvReadbackRows", size: 1, type: "float" }], vertex: "uniform float bvReadbackRows;" };
  }
  bindForSubMesh(ubo) {
    ubo.updateFloat("bvReadbackRows", this.rows);
  }
}

/**
 * A reader of the positions Babylon's VAT skins for `character`'s meshes with `vat` (a bake):
 * read(rowsOf clip, time) → one Float32Array (V×3, world space) per mesh.
 */
export async function vatReader(scene, camera, character, vat) {
  const manager = new BakedVertexAnimationManager(scene);
  manager.texture = vat.texture;
  const rows = Math.ceil(Math.max(...character.meshes.map((m) => m.getTotalVertices())) / READBACK_WIDTH);
  const target = new RenderTargetTexture(
    "bv-readback",
    { width: READBACK_WIDTH, height: rows },
    scene,
    { generateMipMaps: false, type: Constants.TEXTURETYPE_FLOAT, samplingMode: Constants.TEXTURE_NEAREST_SAMPLINGMODE },
  );
  target.clearColor = new Color4(0, 0, 0, 0);
  target.activeCamera = camera;
  const material = new StandardMaterial("bv-readback", scene);
  material.disableLighting = true;
  material.pointsCloud = true;
  material.pointSize = 1;
  material.backFaceCulling = false;
  const plugin = new ReadbackPlugin(material);
  plugin.rows = rows;
  for (const mesh of character.meshes) {
    mesh.bakedVertexAnimationManager = manager;
    mesh.material = material;
    mesh.alwaysSelectAsActiveMesh = true;
  }
  await scene.whenReadyAsync();
  const read = async (clipRows, time) => {
    manager.setAnimationParameters(clipRows.start, clipRows.end, 0, clipRows.rate);
    manager.time = time;
    const out = [];
    for (const mesh of character.meshes) {
      target.renderList = [mesh];
      target.render();
      const texels = await target.readPixels(0, 0, null, true, true);
      const n = mesh.getTotalVertices();
      const xyz = new Float32Array(n * 3);
      for (let i = 0; i < n; i++) {
        xyz[3 * i] = texels[4 * i];
        xyz[3 * i + 1] = texels[4 * i + 1];
        xyz[3 * i + 2] = texels[4 * i + 2];
      }
      out.push(xyz);
    }
    return out;
  };
  return { read, manager, target, material };
}

export function base64(array) {
  const bytes = new Uint8Array(array.buffer, array.byteOffset, array.byteLength);
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
  return btoa(s);
}
