// bonevat view: a bake's crowd in three.js through bonevat-three, next to the source rig played
// by three.js's own SkinnedMesh, with the bone VAT's distance from it as a tint.
// Query: ?count=N&clip=NAME|mix&time=T&pause=1&offsets=0&compare=0&panel=0&frames=N (headless)
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { loadBake, readSkinnedPositions } from "bonevat-three";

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

function bytes(n) {
  return n >= 1 << 20 ? `${(n / (1 << 20)).toFixed(2)} MiB` : `${(n / 1024).toFixed(1)} KiB`;
}

async function main() {
  const bake = await loadBake("/bake/");
  const meta = bake.meta;
  const diag = meta.accuracy?.diagonal ?? Math.max(...meta.meshes.items.map((m) => m.diagonal));
  $("title").textContent = `bonevat · ${meta.name}`;
  if (query.get("panel") === "0") $("panel").style.display = "none";

  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(innerWidth, innerHeight);
  renderer.shadowMap.enabled = true;
  renderer.shadowMap.type = THREE.PCFShadowMap;
  renderer.setScissorTest(true);
  $("view").appendChild(renderer.domElement);

  // the crowd: a square grid, spacing from the character's size
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x2a2f36);
  const spacing = diag * 0.75;
  const side = Math.ceil(Math.sqrt(CAPACITY));
  const crowd = bake.createCrowd(Number(query.get("count") ?? 400), { capacity: CAPACITY });
  const order = [];
  for (let i = 0; i < CAPACITY; i++) {
    const r = Math.floor(Math.sqrt(i));
    const k = i - r * r; // fill square shells from the centre outwards so any count is compact
    const x = k <= r ? r : 2 * r - k;
    const z = k <= r ? k : r;
    order.push([x, z]);
  }
  const matrix = new THREE.Matrix4();
  order.forEach(([x, z], i) => {
    matrix.makeTranslation((x - side / 2) * spacing, 0, (z - side / 2) * spacing);
    crowd.setMatrixAt(i, matrix);
  });
  scene.add(crowd);
  const groundSize = side * spacing * 1.1;
  const ground = new THREE.Mesh(
    new THREE.PlaneGeometry(groundSize, groundSize),
    new THREE.MeshStandardMaterial({ color: 0x6b705c, roughness: 0.95 }),
  );
  ground.rotation.x = -Math.PI / 2;
  ground.receiveShadow = true;
  scene.add(ground);
  scene.add(new THREE.HemisphereLight(0xdde6ff, 0x3a3328, 1.4));
  const sun = new THREE.DirectionalLight(0xffffff, 2.2);
  sun.castShadow = true;
  sun.shadow.mapSize.set(2048, 2048);
  scene.add(sun, sun.target);

  const camera = new THREE.PerspectiveCamera(45, 1, diag * 0.05, diag * 400);
  const controls = new OrbitControls(camera, renderer.domElement);
  const frameCrowd = (n) => {
    const extent = Math.max(1, Math.sqrt(n)) * spacing;
    const cx = (Math.sqrt(n) / 2 - side / 2) * spacing;
    controls.target.set(cx, diag * 0.35, cx);
    camera.position.set(cx + extent * 0.9 + diag, diag * 0.6 + extent * 0.55, cx + extent * 1.3 + diag * 1.5);
    sun.position.set(cx + extent + diag * 2, extent * 2 + diag * 4, cx + extent * 0.5 + diag);
    sun.target.position.set(cx, 0, cx);
    const s = extent * 0.8 + diag * 2;
    Object.assign(sun.shadow.camera, { left: -s, right: s, top: s, bottom: -s, near: 0.1 * diag, far: extent * 6 + diag * 10 });
    sun.shadow.camera.updateProjectionMatrix();
    controls.update();
  };

  // playback: a clip for all, or a random mix; random per-instance start offsets and speeds
  const clipSelect = $("clip");
  for (const c of [...bake.clips.map((c) => c.name), "mix"]) clipSelect.add(new Option(c === "mix" ? "random mix" : c, c));
  clipSelect.value = query.get("clip") ?? bake.clips[0].name;
  $("offsets").checked = query.get("offsets") !== "0";
  $("pause").checked = query.get("pause") === "1";
  $("compare").checked = query.get("compare") !== "0";
  $("count").value = crowd.count;
  const assign = () => {
    const rand = mulberry32(7);
    const offsets = $("offsets").checked;
    for (let i = 0; i < CAPACITY; i++) {
      const clip = clipSelect.value === "mix" ? Math.floor(rand() * bake.clips.length) : bake.clipIndex(clipSelect.value);
      const period = bake.clips[clip].period || 1;
      const start = offsets ? -rand() * period : 0;
      const speed = offsets ? 0.85 + 0.3 * rand() : 1;
      crowd.setPlayback(i, { clip, start, speed, loop: true });
    }
  };
  assign();
  clipSelect.onchange = assign;
  $("offsets").onchange = assign;
  frameCrowd(crowd.count);
  $("count").oninput = () => {
    crowd.count = Number($("count").value);
    $("count-v").textContent = crowd.count;
    frameCrowd(crowd.count);
  };
  $("count-v").textContent = crowd.count;

  // compare: the source rig (three.js SkinnedMesh) | one bone-VAT instance | the bone VAT tinted by error
  const compare = { scene: new THREE.Scene(), camera: new THREE.PerspectiveCamera(35, 1, diag * 0.05, diag * 50) };
  compare.scene.background = new THREE.Color(0x23272d);
  compare.scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2.0));
  const single = bake.createCrowd(1, { castShadow: false, receiveShadow: false });
  single.setMatrixAt(0, matrix.makeTranslation(0, 0, 0));
  compare.scene.add(single);
  const tintParts = [];
  let rig = null;
  let rigError = "source not available";
  const sourceFile = meta.source?.file;
  if (sourceFile) {
    try {
      const gltf = await new GLTFLoader().loadAsync(`/source/${encodeURIComponent(sourceFile)}`);
      const mixer = new THREE.AnimationMixer(gltf.scene);
      const skinned = [];
      gltf.scene.traverse((o) => o.isSkinnedMesh && skinned.push(o));
      rig = { root: gltf.scene, mixer, clips: gltf.animations, skinned, action: null, clipName: null };
      const box = new THREE.Box3().setFromObject(gltf.scene);
      gltf.scene.position.x -= diag * 0.55 + (box.min.x + box.max.x) / 2;
      compare.scene.add(gltf.scene);
      rigError = "";
    } catch (e) {
      rigError = `source not loaded: ${e.message}`;
    }
  }
  // the tinted copy: instance 1 of `single`, colour from the per-vertex distance to the rig
  for (const mesh of single.meshes) {
    const count = mesh.geometry.attributes.position.count;
    const colors = new THREE.BufferAttribute(new Float32Array(count * 3).fill(0.6), 3);
    mesh.geometry.setAttribute("color", colors);
    tintParts.push(colors);
  }
  const tinted = single.meshes.map((m) => {
    const mat = bake.patchMaterial(new THREE.MeshBasicMaterial());
    mat.vertexColors = true; // the error tint, in "color"; the skin stays in bv_color
    const copy = new THREE.InstancedMesh(m.geometry, mat, 1);
    copy.setMatrixAt(0, new THREE.Matrix4().makeTranslation(diag * 0.55, 0, 0));
    copy.frustumCulled = false;
    return copy;
  });
  tinted.forEach((t) => compare.scene.add(t));
  const aimCompare = (aspect) => {
    // three figures side by side, 1.7 diagonals wide: back off until they fit the panel
    const half = Math.tan(THREE.MathUtils.degToRad(compare.camera.fov / 2));
    const dist = Math.max((0.9 * diag) / (half * aspect), (0.45 * diag) / half);
    compare.camera.position.set(0, diag * 0.45, dist);
    compare.camera.lookAt(0, diag * 0.35, 0);
  };

  let compareError = null;
  let align = null; // the rig's world frame ← the bake's mesh frame, fitted once
  const rigPositions = (t, clipName) => {
    if (!rig) return null;
    if (rig.clipName !== clipName) {
      rig.mixer.stopAllAction();
      const clip = rig.clips.find((c) => c.name === clipName) ?? rig.clips[0];
      rig.action = clip ? rig.mixer.clipAction(clip).play() : null;
      rig.clipName = clipName;
    }
    const source = bake.meta.clips.find((c) => c.name === clipName);
    if (rig.action) rig.action.time = (source?.source_start ?? 0) + t;
    rig.mixer.update(0);
    rig.root.updateMatrixWorld(true);
    const out = [];
    const v = new THREE.Vector3();
    for (const m of rig.skinned) {
      const n = m.geometry.attributes.position.count;
      const arr = new Float32Array(3 * n);
      for (let i = 0; i < n; i++) {
        m.getVertexPosition(i, v);
        v.applyMatrix4(m.matrixWorld);
        arr.set([v.x, v.y, v.z], 3 * i);
      }
      out.push(arr);
    }
    return out;
  };
  const measure = (sceneTime) => {
    const p = single.getPlayback(0);
    const t = (sceneTime - p.start) * p.speed;
    const clipName = bake.clips[p.clip].name;
    const period = bake.clips[p.clip].period || 1;
    const local = ((t % period) + period) % period;
    const gpu = readSkinnedPositions(renderer, bake, [{ clip: p.clip, t: local, loop: true }]);
    const ref = rigPositions(local, clipName);
    const ours = new Float32Array(gpu.reduce((n, g) => n + g.positions.length, 0));
    let o = 0;
    for (const g of gpu) {
      ours.set(g.positions, o);
      o += g.positions.length;
    }
    let theirs = null;
    if (ref) {
      theirs = new Float32Array(ref.reduce((n, r) => n + r.length, 0));
      let q = 0;
      for (const r of ref) {
        theirs.set(r, q);
        q += r.length;
      }
    }
    if (!theirs || theirs.length !== ours.length) {
      compareError = theirs ? "vertex counts differ between the source and the bake" : rigError;
      return;
    }
    if (!align) align = fitTranslation(ours, theirs);
    let worst = 0;
    let o2 = 0;
    for (let k = 0; k < gpu.length; k++) {
      const colors = tintParts[k];
      for (let i = 0; i < gpu[k].count; i++, o2++) {
        const dx = ours[3 * o2] + align[0] - theirs[3 * o2];
        const dy = ours[3 * o2 + 1] + align[1] - theirs[3 * o2 + 1];
        const dz = ours[3 * o2 + 2] + align[2] - theirs[3 * o2 + 2];
        const e = Math.sqrt(dx * dx + dy * dy + dz * dz) / diag;
        worst = Math.max(worst, e);
        const s = Math.min(1, e / 1e-3); // red at 1e-3 of the diagonal
        colors.setXYZ(i, 0.55 + 0.45 * s, 0.55 * (1 - s), 0.55 * (1 - s));
      }
      colors.needsUpdate = true;
    }
    compareError = worst;
  };
  // The bake's mesh frame and the rig's world frame differ by where the source put its root:
  // one translation, fitted once from the mean offset at the first measurement.
  function fitTranslation(ours, theirs) {
    const n = ours.length / 3;
    const d = [0, 0, 0];
    for (let i = 0; i < n; i++) for (let k = 0; k < 3; k++) d[k] += (theirs[3 * i + k] - ours[3 * i + k]) / n;
    return d;
  }

  // time, FPS and CPU figures
  let sceneTime = Number(query.get("time") ?? 0);
  let last = performance.now();
  const frameTimes = [];
  const cpuTimes = [];
  $("speed").oninput = () => ($("speed-v").textContent = Number($("speed").value).toFixed(2));
  const longest = Math.max(...bake.clips.map((c) => c.period || c.duration || 1));
  $("scrub").max = longest;
  $("scrub").oninput = () => {
    sceneTime = Number($("scrub").value);
    $("pause").checked = true;
  };
  let frames = 0;
  const m = meta.memory ?? {};
  const figures = [
    `mode ${meta.mode} · ${meta.precision} · ${meta.texture.width}×${meta.texture.height} ${meta.texture.format}`,
    `bones ${meta.bones.length} · clips ${bake.clips.length} · vertices ${meta.meshes.items.reduce((n, i) => n + i.vertices, 0)}`,
    `texture ${bytes(meta.texture.bytes)} · vertex attributes ${bytes(m.vertex_attribute_bytes ?? 0)}`,
    `vertex VAT would need ${bytes(m.vertex_vat_bytes ?? 0)}`,
  ].join("\n");

  function render(now) {
    const cpu0 = performance.now();
    const dt = Math.min(0.1, (now - last) / 1000);
    last = now;
    if (!$("pause").checked) sceneTime += dt * Number($("speed").value);
    $("scrub").value = ((sceneTime % longest) + longest) % longest;
    $("time-v").textContent = sceneTime.toFixed(2);
    bake.time = sceneTime;
    const w = innerWidth;
    const h = innerHeight;
    const split = $("compare").checked ? Math.round(w * 0.6) : w;
    $("compare-label").style.display = $("compare").checked ? "" : "none";
    if ($("compare").checked && (frames % 15 === 0 || $("pause").checked)) measure(sceneTime);
    renderer.setViewport(0, 0, split, h);
    renderer.setScissor(0, 0, split, h);
    camera.aspect = split / h;
    camera.updateProjectionMatrix();
    renderer.render(scene, camera);
    if (split < w) {
      renderer.setViewport(split, 0, w - split, h);
      renderer.setScissor(split, 0, w - split, h);
      compare.camera.aspect = (w - split) / h;
      aimCompare(compare.camera.aspect);
      compare.camera.updateProjectionMatrix();
      renderer.render(compare.scene, compare.camera);
    }
    const cpu = performance.now() - cpu0;
    frameTimes.push(dt * 1000);
    cpuTimes.push(cpu);
    if (frameTimes.length > 60) frameTimes.shift(), cpuTimes.shift();
    const mean = (a) => a.reduce((s, x) => s + x, 0) / Math.max(1, a.length);
    const err = typeof compareError === "number" ? `max ${compareError.toExponential(2)} of the diagonal` : compareError ?? "—";
    $("stats").textContent = `${figures}\ninstances ${crowd.count}\nFPS ${(1000 / Math.max(1e-3, mean(frameTimes))).toFixed(1)} · CPU ${mean(cpuTimes).toFixed(2)} ms/frame\nrig vs bone VAT: ${err}`;
    frames++;
  }
  addEventListener("resize", () => renderer.setSize(innerWidth, innerHeight));

  // headless checks: ?frames=N renders N frames at fixed steps, then reports
  const fixed = Number(query.get("frames") ?? 0);
  if (fixed > 0) {
    for (let i = 0; i < fixed; i++) render(last + 1000 / 30);
    window.__bonevat = {
      frames,
      count: crowd.count,
      time: sceneTime,
      compareError,
      programs: renderer.info.programs.length,
      stats: $("stats").textContent,
    };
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
