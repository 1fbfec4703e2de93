// JS CPU ms per frame and draw calls of one crowd of N characters drawn (a) by bonevat-babylon
// (loadBonevat: thin instances, the bake's GLSL in the source materials), (b) by Babylon's own
// BakedVertexAnimationManager (its VertexAnimationBaker's texture, thin instances with the
// per-instance bakedVertexAnimationSettingsInstanced vec4), same character, clips, grid, camera.
// Per frame: the clock advanced (bonevat: bake.time; Babylon: manager.time) and scene.render(),
// timed on the page's thread; then, untimed, a 1-pixel readPixels waits for the GL to finish, so
// the next frame's figure is not a wait on SwiftShader (which draws WebGL2 on the CPU here).
// Query: ?glb=URL&bake=URL&clips=[...]&counts=1000,5000&frames=10&warmup=3
import { BakedVertexAnimationManager } from "@babylonjs/core/BakedVertexAnimation/bakedVertexAnimationManager.js";
import { ArcRotateCamera } from "@babylonjs/core/Cameras/arcRotateCamera.js";
import { HemisphericLight } from "@babylonjs/core/Lights/hemisphericLight.js";
import { Matrix, Vector3 } from "@babylonjs/core/Maths/math.vector.js";
import { SceneInstrumentation } from "@babylonjs/core/Instrumentation/sceneInstrumentation.js";
import { loadBonevat } from "bonevat-babylon";
import { bakeBabylonVat, createScene, loadCharacter } from "/tests/babylon_vat.js";

const query = new URLSearchParams(location.search);
const counts = (query.get("counts") ?? "1000,5000").split(",").map(Number);
const frames = Number(query.get("frames") ?? 10);
const warmup = Number(query.get("warmup") ?? 3);
const clips = JSON.parse(query.get("clips"));

function median(a) {
  const s = [...a].sort((x, y) => x - y);
  return s.length % 2 ? s[(s.length - 1) >> 1] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
}

// instance i: on a square grid `spacing` apart, centred on the origin; clip i mod (clips with
// motion), phase spread over the clip
function grid(n, spacing) {
  const side = Math.ceil(Math.sqrt(n));
  return (i) => Matrix.Translation(((i % side) - side / 2) * spacing, 0, (Math.floor(i / side) - side / 2) * spacing);
}

function stage(scene, n, spacing, height) {
  new HemisphericLight("sky", new Vector3(0, 1, 0), scene);
  const side = Math.ceil(Math.sqrt(n)) * spacing;
  const camera = new ArcRotateCamera("camera", -Math.PI / 3, Math.PI / 3, side * 1.1, new Vector3(0, height / 2, 0), scene);
  camera.minZ = height * 0.05;
  camera.maxZ = side * 10;
  scene.activeCamera = camera;
}

async function timeFrames(scene, advance) {
  const engine = scene.getEngine();
  const gl = engine._gl;
  const pixel = new Uint8Array(4);
  const instrumentation = new SceneInstrumentation(scene);
  instrumentation.captureFrameTime = false;
  const cpu = [];
  const calls = [];
  await scene.whenReadyAsync();
  for (let f = 0; f < warmup + frames; f++) {
    const t0 = performance.now();
    advance(f / 30);
    scene.render();
    const t1 = performance.now();
    const drawn = instrumentation.drawCallsCounter.current;
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
    if (f >= warmup) {
      cpu.push(t1 - t0);
      calls.push(drawn);
    }
  }
  instrumentation.dispose();
  return { cpu_ms: median(cpu), cpu_min_ms: Math.min(...cpu), cpu_max_ms: Math.max(...cpu), calls: median(calls), frames };
}

const moving = clips.filter((c) => c.frames > 1);

async function bonevatRun(canvas, n) {
  const { engine, scene } = createScene(canvas);
  const crowd = await loadBonevat(scene, query.get("bake"), { count: n });
  const box = crowd.bake.meta.meshes.items[0].bounds[0];
  const height = box.max[1] - box.min[1];
  const place = grid(n, height * 0.8);
  for (let i = 0; i < n; i++) {
    place(i).copyToArray(crowd.matrices, 16 * i);
    const c = moving[i % moving.length];
    crowd.setPlayback(i, { clip: c.name, start: -((i * 0.37) % (c.frames / c.rate)), speed: 1, loop: true });
  }
  crowd.count = n; // the matrices written above: bounds and buffers refreshed once
  for (const m of crowd.meshes) m.thinInstanceBufferUpdated("matrix");
  stage(scene, n, height * 0.8, height);
  const out = await timeFrames(scene, (t) => {
    crowd.time = t;
  });
  scene.dispose();
  engine.dispose();
  return { n, contender: "bonevat-babylon", ...out };
}

async function babylonRun(canvas, n) {
  const { engine, scene } = createScene(canvas);
  const character = await loadCharacter(scene, query.get("glb"));
  const vat = bakeBabylonVat(scene, character, clips, { half: query.get("half") === "1" });
  const manager = new BakedVertexAnimationManager(scene);
  manager.texture = vat.texture;
  const mesh0 = character.meshes[0];
  mesh0.refreshBoundingInfo();
  const ext = mesh0.getBoundingInfo().boundingBox.extendSize;
  const height = ext.y * 2;
  const place = grid(n, height * 0.8);
  const matrices = new Float32Array(16 * n);
  const settings = new Float32Array(4 * n);
  const rows = vat.rows.filter((r, k) => clips[k].frames > 1);
  for (let i = 0; i < n; i++) {
    place(i).copyToArray(matrices, 16 * i);
    const r = rows[i % rows.length];
    settings.set([r.start, r.end, (i * 0.37 * r.rate) % (r.end - r.start + 1), r.rate], 4 * i);
  }
  for (const mesh of character.meshes) {
    mesh.bakedVertexAnimationManager = manager;
    mesh.thinInstanceSetBuffer("matrix", matrices, 16, true);
    mesh.thinInstanceSetBuffer("bakedVertexAnimationSettingsInstanced", settings, 4, true);
    mesh.thinInstanceRefreshBoundingInfo(false);
  }
  stage(scene, n, height * 0.8, height);
  const out = await timeFrames(scene, (t) => {
    manager.time = t;
  });
  const texture = { bytes: vat.bytes, width: vat.width, height: vat.height };
  scene.dispose();
  engine.dispose();
  return { n, contender: "Babylon BakedVertexAnimationManager", ...out, texture };
}

async function main() {
  const rows = [];
  for (const n of counts) {
    for (const run of [bonevatRun, babylonRun]) {
      const canvas = document.createElement("canvas");
      canvas.width = 640;
      canvas.height = 360;
      document.body.appendChild(canvas);
      rows.push(await run(canvas, n));
      canvas.remove();
    }
  }
  const gl = document.createElement("canvas").getContext("webgl2");
  const info = gl.getExtension("WEBGL_debug_renderer_info");
  return { rows, renderer: info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER) };
}

window.__bonevat = main().catch((e) => ({ error: String(e.stack ?? e) }));
