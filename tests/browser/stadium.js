// A LodCrowd placed as the job says, updated for each of the job's cameras: per instance the
// bucket (mesh level, influences) its cell chose or null (culled), three.js's count of what it
// drew; then one instance's skinned positions read back through each bucket's material path.
import * as THREE from "three";
import { loadBake } from "bonevat-three";
import { loadLods, LodCrowd, readLodPositions } from "bonevat-three/lod";

function toBase64(floats) {
  const bytes = new Uint8Array(floats.buffer, floats.byteOffset, floats.byteLength);
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

async function run() {
  const job = await (await fetch(new URLSearchParams(location.search).get("job"))).json();
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setSize(64, 64);
  const bake = await loadBake(job.url);
  const crowd = new LodCrowd(bake, await loadLods(bake), job.matrices.length, { cellSize: job.cellSize });
  const m = new THREE.Matrix4();
  job.matrices.forEach((e, i) => crowd.setMatrixAt(i, m.fromArray(e)));
  for (const [i, p] of Object.entries(job.playback)) crowd.setPlayback(Number(i), p);
  const scene = new THREE.Scene();
  scene.add(crowd);
  const out = { cameras: [], readback: [], buckets: crowd.buckets.map((b) => [b.level, b.influences]) };
  for (const c of job.cameras) {
    const camera = new THREE.PerspectiveCamera(c.fov, 1, c.near, c.far);
    camera.position.fromArray(c.position);
    camera.lookAt(new THREE.Vector3().fromArray(c.target));
    const stats = crowd.update(camera, c.height);
    renderer.info.reset();
    renderer.info.autoReset = false;
    renderer.render(scene, camera);
    const chosen = new Array(crowd.count).fill(null);
    for (const cell of crowd.cellList) {
      if (cell.bucket < 0) continue;
      const b = crowd.buckets[cell.bucket];
      for (let s = cell.start; s < cell.start + cell.count; s++) chosen[s] = [b.level, b.influences];
    }
    const levels = Array.from({ length: crowd.count }, (_, i) => chosen[crowd.slotOf(i)]);
    const { calls, triangles, points, lines } = renderer.info.render;
    out.cameras.push({ levels, stats, calls, triangles, points, lines, cellSize: crowd.cellSizeUsed });
  }
  const r = job.readback;
  for (const [level, influences] of out.buckets) {
    const parts = readLodPositions(renderer, crowd, r.instance, level, influences, r.time);
    out.readback.push({ level, influences, parts: parts.map((p) => ({ count: p.count, positions: toBase64(p.positions) })) });
  }
  renderer.dispose();
  return out;
}

window.__bonevat = run().catch((e) => ({ error: String(e.stack ?? e) }));
