// Read back the skinned positions the browser's GPU computes through bonevat-babylon's material
// plugin (readSkinnedPositions: one point per vertex into a float render target) for the job's
// bakes, materials and cases, on Babylon's WebGL2 engine, then (job.webgpu) on its WebGPUEngine in
// the same page; the tests compare them with the decoder.
import { Engine } from "@babylonjs/core/Engines/engine.js";
import { WebGPUEngine } from "@babylonjs/core/Engines/webgpuEngine.js";
import { Scene } from "@babylonjs/core/scene.js";
import { FreeCamera } from "@babylonjs/core/Cameras/freeCamera.js";
import { Vector3 } from "@babylonjs/core/Maths/math.vector.js";
import { PBRMaterial } from "@babylonjs/core/Materials/PBR/pbrMaterial.js";
import { StandardMaterial } from "@babylonjs/core/Materials/standardMaterial.js";
import { DirectionalLight } from "@babylonjs/core/Lights/directionalLight.js";
import { ShadowGenerator } from "@babylonjs/core/Lights/Shadows/shadowGenerator.js";
import "@babylonjs/core/Lights/Shadows/shadowGeneratorSceneComponent.js";
import { Ray } from "@babylonjs/core/Culling/ray.js";
import { Matrix } from "@babylonjs/core/Maths/math.vector.js";
import { ExrLoaderGlobalConfiguration } from "@babylonjs/core/Materials/Textures/Loaders/EXR/exrLoader.configuration.js";
import { loadBake, loadBonevat, readSkinnedPositions } from "bonevat-babylon";

function toBase64(floats) {
  const bytes = new Uint8Array(floats.buffer, floats.byteOffset, floats.byteLength);
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

// "source": a clone of the glTF material as Babylon's loader made it (PBRMaterial)
const MATERIALS = {
  source: null,
  pbr: (scene) => new PBRMaterial("pbr", scene),
  standard: (scene) => new StandardMaterial("standard", scene),
};

// Every run of `runs` on `engine`: [{ id, parts: [{ count, positions (base64 float32) }], bakeId, materials }]
async function readRuns(engine, runs) {
  const scene = new Scene(engine);
  scene.activeCamera = new FreeCamera("camera", new Vector3(0, 0, -5), scene);
  const out = [];
  const loaded = new Map();
  for (const run of runs) {
    const began = performance.now();
    const key = `${run.url}|${run.interpolate}`;
    if (!loaded.has(key)) loaded.set(key, await loadBake(scene, run.url, { interpolate: run.interpolate }));
    const bake = loaded.get(key);
    const parts = await readSkinnedPositions(bake, run.cases, MATERIALS[run.material ?? "source"]);
    out.push({
      id: run.id,
      parts: parts.map((p) => ({ count: p.count, positions: toBase64(p.positions) })),
      bakeId: bake.id,
      materials: bake.parts.map((p) => p.material?.getClassName() ?? null),
      // Babylon's ShaderLanguage of the materials the plugin patched: 0 GLSL, 1 WGSL
      languages: bake.parts.map((p) => p.material?.shaderLanguage ?? null),
      sections: bake.clips.map((c) => c.sections),
      seconds: (performance.now() - began) / 1000,
    });
  }
  scene.dispose();
  return out;
}

// The job's WebGPU runs and crowd scene on Babylon's WebGPUEngine (a canvas of its own):
// { runs, crowds, adapter, name, seconds, lost } or { error }.
async function webgpuRuns(runs, crowds) {
  const started = performance.now();
  const canvas = document.createElement("canvas");
  canvas.width = canvas.height = 64;
  document.body.appendChild(canvas);
  const engine = new WebGPUEngine(canvas, { antialias: false });
  let lost = null;
  try {
    await engine.initAsync();
    engine._device.lost.then((info) => (lost = `${info.reason}: ${info.message}`));
    const out = { runs: await readRuns(engine, runs), adapter: engine._adapterInfo?.architecture, name: engine.name };
    const began = performance.now();
    if (crowds) out.crowds = await crowdScene(engine, crowds);
    out.crowdSeconds = (performance.now() - began) / 1000;
    out.seconds = (performance.now() - started) / 1000;
    out.lost = lost;
    return out;
  } catch (e) {
    return { error: String(e?.stack ?? e), lost };
  } finally {
    engine.dispose();
  }
}

async function run() {
  const started = performance.now();
  const job = await (await fetch(new URLSearchParams(location.search).get("job"))).json();
  const engine = new Engine(document.getElementById("c"), false, { preserveDrawingBuffer: false });
  const out = { runs: [], renderer: engine.getGlInfo().renderer, version: engine.webGLVersion };
  out.runs = await readRuns(engine, job.runs);
  if (job.crowds) out.crowds = await crowdScene(engine, job.crowds);
  // where the EXR loader's fflate came from (the test blocks every other origin), and that it ran
  out.fflate = { url: ExrLoaderGlobalConfiguration.FFLATEUrl, loaded: typeof globalThis.fflate?.unzlibSync === "function" };
  out.seconds = (performance.now() - started) / 1000;
  engine.dispose();
  if (job.webgpu) out.webgpu = await webgpuRuns(job.webgpu.runs, job.webgpu.crowds);
  return out;
}

async function sum(texture) {
  const pixels = await texture.readPixels();
  let total = 0;
  for (let i = 0; i < pixels.length; i++) total += pixels[i] * ((i % 97) + 1);
  return total;
}

// What the GL holds of a thin-instance buffer (WebGL2 only: WebGPU has no synchronous readback),
// read through Babylon's own binding so its state cache stays true.
function glBuffer(engine, vertexBuffer, length) {
  const gl = engine._gl;
  const data = new Float32Array(length);
  engine.bindArrayBuffer(vertexBuffer.getBuffer());
  gl.getBufferSubData(gl.ARRAY_BUFFER, 0, data);
  engine.bindArrayBuffer(null);
  return data;
}

// Two bakes' crowds in one scene (the first with its source PBR materials, the second with a
// StandardMaterial), a directional light's ShadowGenerator casting both: the shadow map at two
// scene times (the depth pass skins: it changes), twice at one time (it is deterministic),
// picking by the per-clip bounds, and the thin instances' culling box. On WebGL2, the playback and
// matrix buffers the GL draws from after the first frame, against the crowd's own arrays.
async function crowdScene(engine, crowds) {
  const scene = new Scene(engine);
  const camera = new FreeCamera("camera", new Vector3(0, 1, -8), scene);
  camera.setTarget(Vector3.Zero());
  const light = new DirectionalLight("sun", new Vector3(-0.3, -1, 0.4), scene);
  light.position = new Vector3(3, 10, -4);
  const shadows = new ShadowGenerator(256, light);
  const out = [];
  const loaded = [];
  for (const [k, c] of crowds.entries()) {
    const material = c.material === "standard" ? () => new StandardMaterial(`standard ${k}`, scene) : undefined;
    const crowd = await loadBonevat(scene, c.url, { count: 3, material });
    for (let i = 0; i < 3; i++) {
      crowd.setMatrixAt(i, Matrix.Translation(3 * i, 0, 4 * k));
      crowd.setPlayback(i, { clip: c.clip, start: -0.1 * i });
    }
    crowd.castShadows(shadows);
    loaded.push(crowd);
  }
  await scene.whenReadyAsync();
  const render = async (t) => {
    for (const crowd of loaded) crowd.time = t;
    scene.render();
    return await sum(shadows.getShadowMap());
  };
  const a = await render(0.2);
  const uploaded = engine._gl
    ? loaded.map((crowd) =>
        crowd.meshes.map((m) => {
          const n = crowd.count;
          const playback = glBuffer(engine, m.getVertexBuffer("bv_playback"), 4 * n);
          const matrices = glBuffer(engine, m.getVertexBuffer("world0"), 16 * n);
          const same = (x, y) => x.every((v, j) => v === y[j]);
          return same(playback, crowd.playback.subarray(0, 4 * n)) && same(matrices, crowd.matrices.subarray(0, 16 * n));
        }),
      )
    : null;
  const b = await render(0.7);
  const a2 = await render(0.2);
  for (const [k, crowd] of loaded.entries()) {
    // a ray straight down through instance 1's place hits instance 1
    const ray = new Ray(new Vector3(3, 50, 4 * k), new Vector3(0, -1, 0), 100);
    const pick = crowd.pickInstance(ray);
    const miss = crowd.pickInstance(new Ray(new Vector3(1.5, 50, 4 * k + 100), new Vector3(0, -1, 0), 100));
    const info = crowd.meshes[0].getBoundingInfo().boundingBox;
    out.push({
      pick: pick?.index ?? null,
      miss,
      boxMin: info.minimumWorld.asArray(),
      boxMax: info.maximumWorld.asArray(),
      materials: crowd.meshes.map((m) => m.material.getClassName()),
      plugins: crowd.meshes.map((m) => Boolean(m.material.pluginManager?.getPlugin("Bonevat"))),
    });
  }
  return { shadowSums: [a, b, a2], crowds: out, uploaded };
}

window.__bonevat = run();
