// bonevat view --stadium N: N instances of the bake seated in a stadium bowl, drawn by bonevat-three's
// LodCrowd (cells culled and switched by mesh LOD × influences from the bake's switch distances).
// Props: a flag in the right hand of a fraction of the spectators (LodCrowd.attach: the bake's
// bv_bone_transform per holder, one draw per LOD bucket).
// Query: ?count=N&frames=N (headless: render N frames, then report)&time=T&seed=S&props=F (0: none)
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { loadBake } from "bonevat-three";
import { loadLods, LodCrowd } from "bonevat-three/lod";
import { bowlScenery, flagMesh, handBone, propHolders, propOffset, seatCrowd } from "./stadium_layout.js";

const query = new URLSearchParams(location.search);
const $ = (id) => document.getElementById(id);

async function main() {
  const bake = await loadBake("/bake/");
  const meta = bake.meta;
  const count = Number(query.get("count") ?? 100000);
  const levels = await loadLods(bake);
  const crowd = new LodCrowd(bake, levels, count);
  const bowl = seatCrowd(crowd, bake, count, Number(query.get("seed") ?? 7));
  const hand = handBone(meta);
  const fraction = Number(query.get("props") ?? 0.15);
  const flags = hand && fraction > 0 ? crowd.attach(flagMesh(bowl.height), hand, propOffset(bake, hand), { instances: propHolders(count, fraction) }) : null;
  $("title").textContent = `bonevat stadium · ${meta.name} × ${count.toLocaleString("en")}`;

  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(innerWidth, innerHeight);
  $("view").appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x8fb3d9);
  scene.fog = new THREE.Fog(0x8fb3d9, bowl.a * 3, bowl.a * 8);
  scene.add(crowd, bowlScenery(bowl));
  scene.add(new THREE.HemisphereLight(0xeef3ff, 0x4a4036, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 2.0);
  sun.position.set(bowl.a, bowl.a * 1.5, bowl.b * 0.5);
  scene.add(sun);

  const outer = bowl.a + bowl.rows * bowl.row;
  const camera = new THREE.PerspectiveCamera(50, innerWidth / innerHeight, bowl.height * 0.1, outer * 10);
  const controls = new OrbitControls(camera, renderer.domElement);
  // just above the back of the stands on a long side, looking along the curve of the rows
  const depth = bowl.rows * bowl.row;
  const onBowl = (phi, out, y) => new THREE.Vector3((bowl.a + out) * Math.cos(phi), y, (bowl.b + out) * Math.sin(phi));
  camera.position.copy(onBowl(-Math.PI / 2, depth + 4 * bowl.height, bowl.rows * bowl.rise + 5 * bowl.height));
  controls.target.copy(onBowl(-Math.PI / 2 + 0.45, 0.5 * depth, 0));
  controls.update();

  const levelsText = levels.map((l) => `LOD${l.level} ${l.vertices.toLocaleString("en")} v`).join(" · ");
  const lodNote = levels.length > 1 ? levelsText : "no mesh LODs in this bake (bonevat bake --lods): LOD 0 only";
  const switchNote = meta.mesh_lods?.switch ? "" : "\nno switch distances in bonevat.json: influence and mesh LOD off";
  let sceneTime = Number(query.get("time") ?? 0);
  let last = performance.now();
  const cpuTimes = [];
  let stats = null;
  const size = new THREE.Vector2();
  function render(now) {
    const t0 = performance.now();
    sceneTime += Math.min(0.1, (now - last) / 1000);
    last = now;
    bake.time = sceneTime;
    stats = crowd.update(camera, renderer.getDrawingBufferSize(size).y);
    renderer.render(scene, camera);
    cpuTimes.push(performance.now() - t0);
    if (cpuTimes.length > 60) cpuTimes.shift();
    const used = stats.buckets.filter((b) => b.instances).map((b) => `  LOD${b.level} × ${b.influences} infl: ${b.instances.toLocaleString("en")}`);
    $("stats").textContent = [
      `${lodNote}${switchNote}`,
      `cells ${stats.visibleCells}/${stats.cells} drawn · draw calls ${renderer.info.render.calls}`,
      `instances drawn ${stats.instances.toLocaleString("en")} of ${count.toLocaleString("en")}`,
      ...used,
      `skinned vertices/frame ${(stats.skinnedVertices / 1e6).toFixed(2)} M (LOD 0 for all: ${((levels[0].vertices * count) / 1e6).toFixed(1)} M)`,
      `CPU ${(cpuTimes.reduce((s, x) => s + x, 0) / cpuTimes.length).toFixed(2)} ms/frame (update + render)`,
      flags
        ? `flags in ${hand}: ${flags.instances.length.toLocaleString("en")} holders, ${stats.props[0].instances.toLocaleString("en")} drawn`
        : `props in hands: none (${hand ? "props=0" : "no hand bone in sockets.bones"})`,
    ].join("\n");
  }
  addEventListener("resize", () => {
    renderer.setSize(innerWidth, innerHeight);
    camera.aspect = innerWidth / innerHeight;
    camera.updateProjectionMatrix();
  });
  const fixed = Number(query.get("frames") ?? 0);
  if (fixed > 0) {
    const gl = renderer.getContext();
    const pixel = new Uint8Array(4);
    const frameMs = [];
    for (let i = 0; i < fixed; i++) {
      const t0 = performance.now();
      render(last + 1000 / 30);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel); // wait for the GL: the frame is drawn
      frameMs.push(performance.now() - t0);
    }
    window.__bonevat = { count, frames: fixed, frameMs, stats, calls: renderer.info.render.calls, text: $("stats").textContent };
    return;
  }
  renderer.setAnimationLoop(render);
  window.__bonevat = { started: true };
}

main().catch((e) => {
  console.error(e);
  document.body.insertAdjacentHTML("beforeend", `<pre style="position:absolute;bottom:0;color:#f88">${e.stack ?? e}</pre>`);
  window.__bonevat = { error: String(e.stack ?? e) };
});
