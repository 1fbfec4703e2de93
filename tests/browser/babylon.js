// Read back the skinned positions the browser's GPU computes through bonevat-babylon's material
// plugin (readSkinnedPositions: one point per vertex into a float render target) for the job's
// bakes, materials and cases, on Babylon's WebGL2 engine; the test compares them with the decoder.
import { Engine } from "@babylonjs/core/Engines/engine.js";
import { Scene } from "@babylonjs/core/scene.js";
import { FreeCamera } from "@babylonjs/core/Cameras/freeCamera.js";
import { Vector3 } from "@babylonjs/core/Maths/math.vector.js";
import { PBRMaterial } from "@babylonjs/core/Materials/PBR/pbrMaterial.js";
import { StandardMaterial } from "@babylonjs/core/Materials/standardMaterial.js";
import { loadBake, readSkinnedPositions } from "bonevat-babylon";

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

async function run() {
  const job = await (await fetch(new URLSearchParams(location.search).get("job"))).json();
  const engine = new Engine(document.getElementById("c"), false, { preserveDrawingBuffer: false });
  const scene = new Scene(engine);
  scene.activeCamera = new FreeCamera("camera", new Vector3(0, 0, -5), scene);
  const out = { runs: [], renderer: engine.getGlInfo().renderer, version: engine.webGLVersion };
  const loaded = new Map();
  for (const run of job.runs) {
    const key = `${run.url}|${run.interpolate}`;
    if (!loaded.has(key)) loaded.set(key, await loadBake(scene, run.url, { interpolate: run.interpolate }));
    const bake = loaded.get(key);
    const parts = await readSkinnedPositions(bake, run.cases, MATERIALS[run.material ?? "source"]);
    out.runs.push({
      id: run.id,
      parts: parts.map((p) => ({ count: p.count, positions: toBase64(p.positions) })),
      bakeId: bake.id,
      materials: bake.parts.map((p) => p.material?.getClassName() ?? null),
    });
  }
  engine.dispose();
  return out;
}

window.__bonevat = run();
