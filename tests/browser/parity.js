// Read back the skinned positions the browser's GPU computes through bonevat-three's patched
// materials (readSkinnedPositions: one point per vertex into a float render target) for the
// job's bakes, materials and cases; the test compares them with the decoder.
import * as THREE from "three";
import { loadBake, readSkinnedPositions } from "bonevat-three";

function toBase64(floats) {
  const bytes = new Uint8Array(floats.buffer, floats.byteOffset, floats.byteLength);
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

const MATERIALS = {
  basic: () => new THREE.MeshBasicMaterial(),
  standard: () => new THREE.MeshStandardMaterial(),
  physical: () => new THREE.MeshPhysicalMaterial(),
  lambert: () => new THREE.MeshLambertMaterial(),
  phong: () => new THREE.MeshPhongMaterial(),
  toon: () => new THREE.MeshToonMaterial(),
  depth: () => new THREE.MeshDepthMaterial({ depthPacking: THREE.RGBADepthPacking }),
  distance: () => new THREE.MeshDistanceMaterial(),
  // UV channel 1 in use by the material: three.js declares its own uv1, bonevat must not clash
  aouv1: () => {
    const ao = new THREE.DataTexture(new Uint8Array([255, 255, 255, 255]), 1, 1);
    ao.needsUpdate = true;
    ao.channel = 1;
    return new THREE.MeshStandardMaterial({ aoMap: ao });
  },
};

async function run() {
  const job = await (await fetch(new URLSearchParams(location.search).get("job"))).json();
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setSize(64, 64);
  const gl = renderer.getContext();
  const out = { runs: [], renderer: gl.getParameter(gl.RENDERER), version: gl.getParameter(gl.VERSION) };
  const loaded = new Map();
  for (const run of job.runs) {
    const key = `${run.url}|${run.interpolate}`;
    if (!loaded.has(key)) loaded.set(key, await loadBake(run.url, { interpolate: run.interpolate }));
    const bake = loaded.get(key);
    const parts = readSkinnedPositions(renderer, bake, run.cases, MATERIALS[run.material ?? "basic"]);
    out.runs.push({
      id: run.id,
      parts: parts.map((p) => ({ count: p.count, positions: toBase64(p.positions) })),
      cacheKey: bake.cacheKey,
      rowOriginTop: bake.rowOriginTop,
    });
  }
  renderer.dispose();
  return out;
}

window.__bonevat = run();
