// A bonevat crowd with a tenth of its instances mid-fade: no fade, mesh-space fades (bv_skin_blend in
// the vertex shader) and joint-space fades (the pose pass, then bv_skin_pose), one after the other on
// one renderer and camera. Per frame: CPU ms (bake.time, crowd.update, renderer.render: the page's
// thread), pass ms (crowd.update then gl.finish: the pose pass alone, drawn and finished) and frame
// ms (everything, then waiting for the GL to finish: a 1-pixel readPixels).
// Query: ?count=1000&fading=0.1&frames=8&warmup=2&from=Walk&to=Run
import * as THREE from "three";
import { loadBake } from "bonevat-three";

const query = new URLSearchParams(location.search);
const count = Number(query.get("count") ?? 1000);
const fading = Number(query.get("fading") ?? 0.1);
const frames = Number(query.get("frames") ?? 8);
const warmup = Number(query.get("warmup") ?? 1);

function median(a) {
  const s = [...a].sort((x, y) => x - y);
  return s.length % 2 ? s[(s.length - 1) >> 1] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
}

// One crowd of a bake on the grid, playing `from`; its first `faders` instances spread over it.
function makeCrowd(bake, scene, diag) {
  const crowd = bake.createCrowd(count, { castShadow: false, receiveShadow: false });
  const side = Math.ceil(Math.sqrt(count));
  const m = new THREE.Matrix4();
  for (let i = 0; i < count; i++) {
    const x = ((i % side) - side / 2) * diag * 0.75;
    const z = (Math.floor(i / side) - side / 2) * diag * 0.75;
    crowd.setMatrixAt(i, m.makeTranslation(x, 0, z));
  }
  scene.add(crowd);
  return crowd;
}

async function main() {
  const bake = await loadBake("/bake/");
  const plain = await loadBake("/bake/", { fades: false }); // bv_skin alone: the shader before fades
  const names = bake.clips.map((c) => c.name);
  const from = query.get("from") ?? names[0];
  const to = query.get("to") ?? names[names.length - 1];
  const diag = bake.meta.accuracy?.diagonal ?? 1;
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setPixelRatio(1);
  renderer.setSize(640, 360);
  document.body.appendChild(renderer.domElement);
  const gl = renderer.getContext();
  const pixel = new Uint8Array(4);
  const scene = new THREE.Scene();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2));
  const camera = new THREE.PerspectiveCamera(45, 640 / 360, diag * 0.05, diag * 1000);
  const extent = Math.sqrt(count) * diag * 0.75;
  camera.position.set(extent * 0.9, extent * 0.6 + diag, extent * 1.1 + diag * 2);
  camera.lookAt(0, 0, 0);
  const period = bake.clips[bake.clipIndex(from)].period || 1;
  const faders = Math.round(count * fading);
  const rows = [];
  for (const space of ["plain", "none", "mesh", "joint"]) {
    const owner = space === "plain" ? plain : bake;
    const crowd = makeCrowd(owner, scene, diag);
    owner.time = 0;
    for (let i = 0; i < count; i++) {
      crowd.setPlayback(i, { clip: from, start: -((i * 0.618) % 1) * period, speed: 1 });
    }
    // every tenth instance mid-fade: a 20 s fade begun 10 s ago, so w stays near ½ while measured
    if (space === "mesh" || space === "joint") {
      for (let k = 0; k < faders; k++) {
        const i = Math.floor((k * count) / faders);
        crowd.crossFade(i, { to, duration: 20, at: -10, start: -10 + (k % 7) * 0.1, space });
      }
    }
    const cpu = [];
    const pass = [];
    const frame = [];
    for (let f = 0; f < warmup + frames; f++) {
      const t0 = performance.now();
      owner.time = f / 30;
      crowd.update(renderer);
      const tp = performance.now();
      gl.finish();
      const tq = performance.now();
      renderer.render(scene, camera);
      const t1 = performance.now();
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
      const t2 = performance.now();
      if (f >= warmup) {
        cpu.push(tp - t0 + (t1 - tq));
        pass.push(tq - t0);
        frame.push(t2 - t0);
      }
    }
    rows.push({
      space,
      fading: space === "none" ? 0 : crowd.fades.size,
      cpu_ms: median(cpu),
      pass_ms: median(pass),
      frame_ms: median(frame),
      calls: renderer.info.render.calls,
    });
    scene.remove(crowd);
    crowd.dispose();
  }
  const info = gl.getExtension("WEBGL_debug_renderer_info");
  const name = info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER);
  return {
    rows,
    renderer: name,
    asset: bake.meta.name,
    mode: bake.meta.mode,
    count,
    from,
    to,
    vertices: bake.parts.reduce((n, p) => n + p.geometry.attributes.position.count, 0),
    bones: bake.meta.bones.length,
  };
}

window.__bonevat = main().catch((e) => ({ error: String(e.stack ?? e) }));
