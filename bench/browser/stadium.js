// The stadium benchmark: N spectators seated in the viewer's bowl (view/stadium_layout.js), drawn
// (a) by LodCrowd: cells culled and switched by mesh LOD × influences, (b) at LOD 0 as one
// InstancedMesh per primitive (bonevat-three's BonevatCrowd), on the same camera path: a seat in
// the stands of the smallest bowl, turning along the row while looking across the pitch.
// Per frame: JS CPU ms (crowd.update + renderer.render, the page's thread), draw calls (three.js's
// count), skinned vertices submitted (instances drawn × their level's vertices). Frames go back to
// back without waiting for the GL: SwiftShader (on the CPU) would take minutes per frame here, and
// the page's thread does not wait for it. The programs are compiled before the path starts.
// Query: ?counts=10000,50000,100000&frames=24&baseFrames=3&warmup=2
//        &profile=1 (time every WebGL call of render(), summed per method and frame: where the
//        render part of the JS frame goes) &discard=1 (GL_RASTERIZER_DISCARD) &sync=1 (wait for
//        the GL after each frame, outside the JS figure: each frame starts with the GPU process
//        idle) &width=640&height=360 (the canvas; the crowd still chooses LODs for 360 px high)
import * as THREE from "three";
import { loadBake } from "bonevat-three";
import { loadLods, LodCrowd } from "bonevat-three/lod";
import { seatCrowd, seats } from "/view/stadium_layout.js";

const query = new URLSearchParams(location.search);
const counts = (query.get("counts") ?? "10000,50000,100000").split(",").map(Number);
const frames = Number(query.get("frames") ?? 24);
const baseFrames = Number(query.get("baseFrames") ?? 3);
const warmup = Number(query.get("warmup") ?? 2);
const discard = query.get("discard") === "1"; // GL_RASTERIZER_DISCARD: the same calls, nothing drawn
const sync = query.get("sync") === "1"; // wait for the GL after every frame (frame ms)
const W = 640;
const H = 360; // the height the crowd's LOD choice is made for, whatever the canvas
const canvasW = Number(query.get("width") ?? W);
const canvasH = Number(query.get("height") ?? H);

function median(a) {
  const s = [...a].sort((x, y) => x - y);
  return s.length % 2 ? s[(s.length - 1) >> 1] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
}

async function main() {
  const bake = await loadBake("/bake/");
  const levels = await loadLods(bake);
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setPixelRatio(1);
  renderer.setSize(canvasW, canvasH);
  document.body.appendChild(renderer.domElement);
  const gl = renderer.getContext();
  const pixel = new Uint8Array(4);
  if (discard) gl.enable(gl.RASTERIZER_DISCARD); // three.js never sets this state
  // profile: every method of the context wrapped to add its time to glMs[name] (three.js calls
  // them through the context object, so the wrappers see every call it makes)
  const glMs = {};
  if (query.get("profile") === "1") {
    const proto = Object.getPrototypeOf(gl);
    for (const name of Object.getOwnPropertyNames(proto)) {
      const desc = Object.getOwnPropertyDescriptor(proto, name);
      if (typeof desc.value !== "function" || name === "constructor") continue;
      const fn = desc.value;
      gl[name] = function (...args) {
        const t = performance.now();
        const r = fn.apply(gl, args);
        glMs[name] = (glMs[name] ?? 0) + performance.now() - t;
        return r;
      };
    }
  }
  // the path: on the top row of the smallest bowl (its seats are every bowl's first seats)
  const small = seats(bake.meta, Math.min(...counts));
  const rowR = small.rows - 1;
  const camera = new THREE.PerspectiveCamera(60, W / H, small.height * 0.1, small.a * 20);
  const place = (f, n) => {
    const phi = Math.PI * (0.9 + (0.35 * f) / Math.max(1, n - 1));
    const a = small.a + rowR * small.row;
    const b = small.b + rowR * small.row;
    camera.position.set(a * Math.cos(phi), rowR * small.rise + small.height * 0.9, b * Math.sin(phi));
    camera.lookAt(0.3 * a * Math.cos(phi + 0.6), 0, 0.3 * b * Math.sin(phi + 0.6));
  };
  const rows = [];
  // the measured frames go between two pauses of the page's thread, their wall-clock bounds
  // (epoch ms) returned: the bench reads the thread's CPU time (/proc schedstat) across them
  const pause = (ms) => new Promise((r) => setTimeout(r, ms));
  const epoch = () => performance.timeOrigin + performance.now();
  const run = async (scene, n, update) => {
    const cpu = [];
    const updates = [];
    const frameMs = [];
    const calls = [];
    const skinned = [];
    const uploaded = [];
    const perMethod = {};
    let window0 = 0;
    for (let f = 0; f < warmup + n; f++) {
      if (f === warmup) {
        await pause(300);
        window0 = epoch();
      }
      place(Math.max(0, f - warmup), n);
      const t0 = performance.now();
      bake.time = f / 30;
      const [verts, entries] = update();
      const tu = performance.now();
      for (const k in glMs) delete glMs[k];
      renderer.render(scene, camera);
      const t1 = performance.now();
      if (f >= warmup) {
        for (const [k, v] of Object.entries(glMs)) (perMethod[k] ??= []).push(v);
        (perMethod["(all GL calls)"] ??= []).push(Object.values(glMs).reduce((a, b) => a + b, 0));
        (perMethod["(render outside GL calls)"] ??= []).push(t1 - tu - Object.values(glMs).reduce((a, b) => a + b, 0));
      }
      if (sync) gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
      const t2 = performance.now();
      if (f >= warmup) {
        cpu.push(t1 - t0);
        updates.push(tu - t0);
        frameMs.push(t2 - t0);
        calls.push(renderer.info.render.calls);
        skinned.push(verts);
        uploaded.push(entries);
      }
    }
    const window1 = epoch();
    await pause(300);
    return {
      window: [window0, window1],
      cpu_ms: median(cpu),
      cpu_max_ms: Math.max(...cpu),
      update_ms: median(updates),
      frame_ms: sync ? median(frameMs) : null,
      calls: median(calls),
      skinned: median(skinned),
      uploaded_per_frame: uploaded.reduce((x, y) => x + y, 0) / n,
      frame_all: sync ? frameMs : null,
      frames: n,
      cpu_all: cpu,
      // per GL method, its median ms per frame over the frames that called it, and in how many
      gl_ms: Object.fromEntries(Object.entries(perMethod).map(([k, v]) => [k, { ms: median(v), max: Math.max(...v), frames: v.length }])),
    };
  };
  const vertices0 = levels[0].vertices;
  // every LodCrowd first, then the LOD-0 crowds: SwiftShader is still drawing what the page
  // submitted when the next measure starts, and the LOD-0 frames are the heaviest by far. Every
  // LodCrowd is built, compiled and uploaded (crowd.compile) before the first path: a compile or a
  // large upload between two paths would wait for SwiftShader to draw every frame before it.
  const crowds = counts.map((n) => {
    const scene = new THREE.Scene();
    scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2));
    const crowd = new LodCrowd(bake, levels, n);
    seatCrowd(crowd, bake, n);
    scene.add(crowd);
    place(0, frames);
    crowd.compile(renderer, scene, camera);
    return { n, scene, crowd };
  });
  // the LOD-0 crowds too: programs compiled, instance buffers uploaded by a draw of no instances
  const flats = (baseFrames > 0 ? counts : []).map((n) => {
    const scene0 = new THREE.Scene();
    scene0.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2));
    const flat = bake.createCrowd(n, { castShadow: false, receiveShadow: false });
    seatCrowd(flat, bake, n);
    scene0.add(flat);
    renderer.compile(scene0, camera);
    const shown = [];
    flat.traverse((m) => m.isInstancedMesh && shown.push([m, m.count]));
    for (const [m] of shown) m.count = 0;
    renderer.render(scene0, camera);
    for (const [m, k] of shown) m.count = k;
    return { n, scene0, flat };
  });
  for (const [k, { n, scene, crowd }] of crowds.entries()) {
    let last = null;
    let rewritten = 0;
    const frame = () => {
      last = crowd.update(camera, H);
      rewritten += last.rewritten;
      return [last.skinnedVertices, last.uploaded];
    };
    if (k === 0) await run(scene, frames, frame); // once unmeasured: V8 compiles the code the frames run
    rewritten = 0;
    const a = await run(scene, frames, frame);
    const row = { n, contender: "LodCrowd (cells, mesh LOD × influences)", ...a, cells: last.cells, visible_cells: last.visibleCells };
    rows.push({ ...row, rewritten_per_frame: rewritten / (warmup + frames), cell_size: crowd.cellSizeUsed, buckets: last.buckets });
  }
  for (const { scene, crowd } of crowds) {
    scene.remove(crowd);
    crowd.dispose();
  }
  renderer.renderLists.dispose();
  for (const { n, scene0, flat } of flats) {
    const b = await run(scene0, baseFrames, () => {
      flat.updateMatrixWorld();
      return [vertices0 * n, 0];
    });
    rows.push({ n, contender: "LOD 0, one InstancedMesh", ...b });
    scene0.remove(flat);
    flat.dispose();
  }
  renderer.renderLists.dispose();
  const info = gl.getExtension("WEBGL_debug_renderer_info");
  const name = info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER);
  return {
    rows,
    renderer: name,
    asset: bake.meta.name,
    levels: levels.map((l) => ({ level: l.level, vertices: l.vertices })),
    switch: bake.meta.mesh_lods?.switch ?? null,
    path: { row: rowR, bowlRows: small.rows },
    canvas: [canvasW, canvasH],
    sync,
    discard,
  };
}

window.__bonevat = main().catch((e) => ({ error: String(e.stack ?? e) }));
