// bonevat view --engine babylon: the bake's crowd drawn by Babylon.js through bonevat-babylon
// (loadBonevat: the GLB through Babylon's glTF loader, the EXR through its EXR loader, the bake's
// GLSL in the source materials, one thin-instanced mesh per part). The same grid, clips and
// per-instance offsets as the three.js viewer's crowd.
// Query: ?count=N&clip=NAME|mix&time=T&pause=1&offsets=0&panel=0&frames=N (headless: result after N frames)
import { ArcRotateCamera } from "@babylonjs/core/Cameras/arcRotateCamera.js";
import { Engine } from "@babylonjs/core/Engines/engine.js";
import { SceneInstrumentation } from "@babylonjs/core/Instrumentation/sceneInstrumentation.js";
import { HemisphericLight } from "@babylonjs/core/Lights/hemisphericLight.js";
import { Color4 } from "@babylonjs/core/Maths/math.color.js";
import { Matrix, Vector3 } from "@babylonjs/core/Maths/math.vector.js";
import { Scene } from "@babylonjs/core/scene.js";
import { loadBonevat } from "bonevat-babylon";

const CAPACITY = 10000;
const query = new URLSearchParams(location.search);
const $ = (id) => document.getElementById(id);

function mulberry32(seed) {
  return () => {
    seed |= 0;
    seed = (seed + 0x6d2b79f5) | 0;
    let t = Math.imul(seed ^ (seed >>> 15), 1 | seed);
    t = (t + Math.imul(t ^ (t >>> 7), 61 | t)) ^ t;
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

async function main() {
  const canvas = $("view");
  const engine = new Engine(canvas, true, { preserveDrawingBuffer: true, stencil: true });
  const scene = new Scene(engine);
  scene.useRightHandedSystem = true; // glTF's axes, as the three.js viewer shows them
  scene.clearColor = new Color4(0.114, 0.125, 0.141, 1);
  new HemisphericLight("sky", new Vector3(0.3, 1, 0.2), scene);
  const crowd = await loadBonevat(scene, "/bake/", { count: 1, capacity: CAPACITY });
  const meta = crowd.bake.meta;
  $("title").textContent = `${meta.name} · Babylon.js · bonevat-babylon`;
  const boxes = meta.meshes.items.flatMap((it) => it.bounds ?? []);
  const lo = [0, 1, 2].map((a) => Math.min(...boxes.map((b) => b.min[a])));
  const hi = [0, 1, 2].map((a) => Math.max(...boxes.map((b) => b.max[a])));
  const size = Math.max(hi[0] - lo[0], hi[2] - lo[2], (hi[1] - lo[1]) * 0.5, 1e-6);
  const height = hi[1] - lo[1];
  const moving = meta.clips.filter((c) => c.frames > 1);
  const clips = moving.length ? moving : meta.clips;
  const select = $("clip");
  for (const name of ["mix", ...clips.map((c) => c.name)]) select.add(new Option(name, name));
  select.value = query.get("clip") ?? (clips.length > 1 ? "mix" : clips[0].name);
  const random = mulberry32(7);
  const phases = Array.from({ length: CAPACITY }, () => random());
  const spacing = size * 1.6;
  const camera = new ArcRotateCamera("camera", -Math.PI / 2.6, Math.PI / 2.8, 1, Vector3.Zero(), scene);
  camera.attachControl(canvas, true);
  camera.wheelPrecision = 50 / size;
  camera.minZ = height * 0.01;

  const layout = (n) => {
    const side = Math.ceil(Math.sqrt(n));
    const offsets = $("offsets").checked;
    crowd.count = n;
    for (let i = 0; i < n; i++) {
      const x = ((i % side) - (side - 1) / 2) * spacing;
      const z = (Math.floor(i / side) - (side - 1) / 2) * spacing;
      crowd.setMatrixAt(i, Matrix.Translation(x, 0, z));
      const clip = select.value === "mix" ? clips[i % clips.length] : clips.find((c) => c.name === select.value);
      const period = clip.loop_period || clip.duration || 1;
      crowd.setPlayback(i, { clip: clip.name, start: offsets ? -phases[i] * period : 0, speed: 1, loop: true });
    }
    const extent = side * spacing;
    const reach = Math.max(extent, height * 3);
    camera.setTarget(new Vector3(0, height * 0.5, 0));
    camera.setPosition(new Vector3(reach * 0.45, reach * 0.5, reach * 0.75)); // above the grid, one corner
    camera.maxZ = reach * 20;
  };
  const count = Number(query.get("count") ?? 400);
  $("count").value = String(count);
  $("count-v").textContent = String(count);
  if (query.get("offsets") === "0") $("offsets").checked = false;
  if (query.get("pause") === "1") $("pause").checked = true;
  if (query.get("panel") === "0") $("panel").style.display = "none";
  layout(count);
  for (const id of ["count", "offsets"]) $(id).addEventListener("input", () => {
    $("count-v").textContent = $("count").value;
    layout(Number($("count").value));
  });
  select.addEventListener("change", () => layout(Number($("count").value)));
  $("speed").addEventListener("input", () => ($("speed-v").textContent = Number($("speed").value).toFixed(2)));

  const instrumentation = new SceneInstrumentation(scene);
  let time = Number(query.get("time") ?? 0);
  let last = performance.now();
  let frames = 0;
  const wanted = Number(query.get("frames") ?? 0);
  await scene.whenReadyAsync();
  return await new Promise((resolve) => {
    engine.runRenderLoop(() => {
      const now = performance.now();
      if (!$("pause").checked) time += ((now - last) / 1000) * Number($("speed").value);
      last = now;
      crowd.time = time;
      scene.render();
      frames++;
      $("stats").textContent = `${crowd.count} instances · ${instrumentation.drawCallsCounter.current} draw calls\n${engine.getFps().toFixed(0)} fps · t ${time.toFixed(2)} s`;
      if (wanted && frames === wanted) {
        engine.stopRenderLoop(); // headless: the picture holds still, and comes back as a PNG
        resolve({ image: canvas.toDataURL("image/png"), engine: "babylon", count: crowd.count, frames, drawCalls: instrumentation.drawCallsCounter.current, clips: clips.length, time });
      }
    });
    window.addEventListener("resize", () => engine.resize());
  });
}

window.__bonevat = main().catch((e) => ({ error: String(e.stack ?? e) }));
