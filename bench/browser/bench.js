// N characters as one bonevat crowd (InstancedMesh per primitive, playback on the GPU) against N
// three.js SkinnedMesh clones of the source, each with its own AnimationMixer playing the same
// clip at its own offset. Per frame: CPU ms (scene update + renderer.render(), what the page's
// thread spends) and frame ms (the same plus waiting for the GL to finish, a 1-pixel readPixels).
// Query: ?counts=100,1000,5000&frames=3&warmup=1
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import * as SkeletonUtils from "three/addons/utils/SkeletonUtils.js";
import { loadBake } from "bonevat-three";

const query = new URLSearchParams(location.search);
const counts = (query.get("counts") ?? "100,1000,5000").split(",").map(Number);
const frames = Number(query.get("frames") ?? 8);
const warmup = Number(query.get("warmup") ?? 1);

function median(a) {
  const s = [...a].sort((x, y) => x - y);
  return s.length % 2 ? s[(s.length - 1) >> 1] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
}

function grid(n, spacing, i) {
  const side = Math.ceil(Math.sqrt(n));
  return new THREE.Vector3((i % side - side / 2) * spacing, 0, (Math.floor(i / side) - side / 2) * spacing);
}

async function main() {
  const bake = await loadBake("/bake/");
  const source = await new GLTFLoader().loadAsync(`/source/${encodeURIComponent(bake.meta.source.file)}`);
  const clip = source.animations.find((c) => c.name === bake.clips[0].name) ?? source.animations[0];
  const diag = bake.meta.accuracy?.diagonal ?? 1;
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setPixelRatio(1);
  renderer.setSize(640, 360);
  document.body.appendChild(renderer.domElement);
  const gl = renderer.getContext();
  const pixel = new Uint8Array(4);
  const camera = new THREE.PerspectiveCamera(45, 640 / 360, diag * 0.05, diag * 1000);
  const rows = [];

  const run = (scene, n, update) => {
    const extent = Math.sqrt(n) * diag * 0.75;
    camera.position.set(extent * 0.9, extent * 0.6 + diag, extent * 1.1 + diag * 2);
    camera.lookAt(0, 0, 0);
    const cpu = [];
    const frame = [];
    for (let f = 0; f < warmup + frames; f++) {
      const t0 = performance.now();
      update(f / 30);
      renderer.render(scene, camera);
      const t1 = performance.now();
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
      const t2 = performance.now();
      if (f >= warmup) {
        cpu.push(t1 - t0);
        frame.push(t2 - t0);
      }
    }
    return { cpu_ms: median(cpu), frame_ms: median(frame), calls: renderer.info.render.calls };
  };
  const lit = (scene) => {
    scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2));
    return scene;
  };

  for (const n of counts) {
    // bonevat: one crowd, per-instance clip offset and speed set once
    const scene = lit(new THREE.Scene());
    const crowd = bake.createCrowd(n, { castShadow: false, receiveShadow: false });
    const m = new THREE.Matrix4();
    for (let i = 0; i < n; i++) {
      crowd.setMatrixAt(i, m.makeTranslation(grid(n, diag * 0.75, i)));
      crowd.setPlayback(i, { clip: 0, start: -((i * 0.618) % 1) * (bake.clips[0].period || 1), speed: 1 });
    }
    scene.add(crowd);
    const a = run(scene, n, (t) => (bake.time = t));
    rows.push({ n, contender: "bonevat InstancedMesh", ...a });
    crowd.dispose();
    // three.js skeletal: N clones, N mixers
    const scene2 = lit(new THREE.Scene());
    const mixers = [];
    for (let i = 0; i < n; i++) {
      const c = SkeletonUtils.clone(source.scene);
      c.position.copy(grid(n, diag * 0.75, i));
      const mixer = new THREE.AnimationMixer(c);
      const action = mixer.clipAction(clip).play();
      action.time = ((i * 0.618) % 1) * clip.duration;
      mixers.push(mixer);
      scene2.add(c);
    }
    let last = 0;
    const b = run(scene2, n, (t) => {
      const dt = t - last;
      last = t;
      for (const mixer of mixers) mixer.update(dt);
    });
    rows.push({ n, contender: "three.js SkinnedMesh clones", ...b });
    scene2.traverse((o) => o.isSkinnedMesh && o.skeleton.dispose());
    renderer.renderLists.dispose();
  }
  const info = gl.getExtension("WEBGL_debug_renderer_info");
  const name = info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER);
  return { rows, renderer: name, ua: navigator.userAgent, asset: bake.meta.name, mode: bake.meta.mode };
}

window.__bonevat = main().catch((e) => ({ error: String(e.stack ?? e) }));
