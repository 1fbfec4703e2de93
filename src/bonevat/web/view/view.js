// bonevat view: a bake's crowd in three.js through bonevat-three, next to the source rig played
// by three.js's own SkinnedMesh, with the bone VAT's distance from it as a tint.
// Query: ?count=N&clip=NAME|mix&time=T&pause=1&offsets=0&compare=0&panel=0&frames=N (headless)
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { loadBake, readSkinnedPositions } from "bonevat-three";
import { createWebGPUProbe } from "./webgpu_probe.js";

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

/** Break a sentence into lines of at most about `width` characters, for the panel's monospace. */
function wrapText(text, width) {
  const lines = [""];
  for (const word of String(text).split(" ")) {
    const last = lines[lines.length - 1];
    if (last && last.length + 1 + word.length > width) lines.push(`  ${word}`);
    else lines[lines.length - 1] = last ? `${last} ${word}` : word;
  }
  return lines.join("\n");
}

function bytes(n) {
  return n >= 1 << 20 ? `${(n / (1 << 20)).toFixed(2)} MiB` : `${(n / 1024).toFixed(1)} KiB`;
}

// The source's meshes as three.js loaded them, in the bake's order, or a sentence saying why they
// cannot be compared. bonevat's order (meshes.items; `bonevat eval` and readSkinnedPositions keep
// it): the skinned mesh nodes of the default scene depth-first, then the meshes rigidly below a
// joint, each node's primitives in order, each primitive's vertices as the file stores them.
// GLTFLoader keeps vertex order too; parser.associations names each object's node and primitive.
// Also the clips by bonevat's names (an unnamed animation k is bonevat's clipk, GLTFLoader's
// animation_k).
function matchSource(gltf, meta, parts) {
  const json = gltf.parser.json;
  const nodes = json.nodes ?? [];
  const roots = json.scenes?.[json.scene ?? 0]?.nodes ?? [];
  if ((meta.sources?.length ?? 1) > 1) return `the bake combines ${meta.sources.length} files; the viewer plays only ${meta.source.file}`;
  const parent = new Map();
  nodes.forEach((n, i) => (n.children ?? []).forEach((c) => parent.set(c, i)));
  const order = [];
  const stack = [...roots].reverse();
  while (stack.length) {
    const i = stack.pop();
    order.push(i);
    stack.push(...[...(nodes[i].children ?? [])].reverse());
  }
  const skinned = order.filter((i) => nodes[i].mesh !== undefined && nodes[i].skin !== undefined);
  const joints = new Set(skinned.flatMap((i) => json.skins?.[nodes[i].skin]?.joints ?? []));
  const belowJoint = (i) => {
    for (let k = i; k !== undefined; k = parent.get(k)) if (joints.has(k)) return true;
    return false;
  };
  const rigid = order.filter((i) => nodes[i].mesh !== undefined && nodes[i].skin === undefined && belowJoint(i));
  const meshNodes = [...skinned, ...rigid];
  const items = meta.meshes.items;
  const names = meshNodes.map((i) => nodes[i].name ?? `node${i}`);
  if (names.length !== items.length || names.some((n, k) => n !== items[k].name)) {
    return `the source's meshes (${names.join(", ")}) are not the bake's (${items.map((i) => i.name).join(", ")})`;
  }
  const assoc = (o) => gltf.parser.associations.get(o);
  const objectOf = new Map();
  gltf.scene.traverse((o) => {
    const a = assoc(o);
    if (a?.nodes !== undefined && !objectOf.has(a.nodes)) objectOf.set(a.nodes, o);
  });
  const rigParts = [];
  const fourOnly = [];
  for (const [k, i] of meshNodes.entries()) {
    const object = objectOf.get(i);
    const mesh = nodes[i].mesh;
    const prims = !object
      ? []
      : assoc(object)?.primitives !== undefined
        ? [object]
        : object.children
            .filter((c) => assoc(c)?.meshes === mesh && assoc(c)?.primitives !== undefined)
            .sort((a, b) => assoc(a).primitives - assoc(b).primitives);
    const ours = parts.filter((p) => p.item === items[k]).map((p) => p.geometry.attributes.position.count);
    const theirs = prims.map((p) => p.geometry?.attributes.position?.count ?? 0);
    if (ours.length !== theirs.length || ours.some((n, j) => n !== theirs[j])) {
      return `mesh '${items[k].name}': the bake has ${ours.join("+")} vertices, three.js loaded ${theirs.join("+") || "none"}`;
    }
    if (prims.some((p) => !p.isMesh)) return `mesh '${items[k].name}' is not drawn as triangles by three.js`;
    rigParts.push(...prims);
    // SkinnedMesh skins with JOINTS_0/WEIGHTS_0 only; verify's rig keeps every influence
    if ((json.meshes?.[mesh]?.primitives ?? []).some((p) => p.attributes?.JOINTS_1 !== undefined)) fourOnly.push(items[k].name);
  }
  const clips = new Map();
  (json.animations ?? []).forEach((a, k) => gltf.animations[k] && clips.set(a.name || `clip${k}`, gltf.animations[k]));
  return { parts: rigParts, clips, fourOnly };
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
  // the compared instance plays the crowd's first instance's clip, from scene time 0 at speed 1
  const follow = () => single.setPlayback(0, { clip: crowd.getPlayback(0).clip, start: 0, speed: 1, loop: true });
  follow();
  clipSelect.addEventListener("change", follow);
  $("offsets").addEventListener("change", follow);
  const tintParts = [];
  // The source as three.js plays it, part for part beside the bake's (see matchSource).
  let rig = null;
  let rigError = "source not available";
  const sourceFile = meta.source?.file;
  if (sourceFile) {
    try {
      const gltf = await new GLTFLoader().loadAsync(`/source/${encodeURIComponent(sourceFile)}`);
      const box = new THREE.Box3().setFromObject(gltf.scene);
      gltf.scene.position.x -= diag * 0.55 + (box.min.x + box.max.x) / 2; // where it is shown
      compare.scene.add(gltf.scene);
      const match = matchSource(gltf, meta, bake.parts);
      if (typeof match === "string") rigError = `not compared: ${match}`;
      else rig = { root: gltf.scene, mixer: new THREE.AnimationMixer(gltf.scene), ...match, action: null, clipName: null };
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

  // The frames. bonevat's skinned positions (bonevat eval, the decoder, the shaders' `transformed`)
  // are in the source's glTF scene space: a delta is G(t)·IBM·M⁻¹ and the encoded vertex M·v, so
  // the bake's frame change M (meshes.bind_to_scene) cancels, leaving the glTF spec's G(t)·IBM·v
  // (joint world matrices; the skinned mesh node's own transform ignored). three.js's GLTFLoader
  // binds every SkinnedMesh with an identity bind matrix (attached mode), so getVertexPosition then
  // matrixWorld gives Σ w·boneWorld·IBM·v in three.js world space: the same, carried by the
  // matrixWorld of gltf.scene, which here is only the translation that places the rig on the left.
  // A rigid mesh under a joint is a plain Mesh, its node's world · v on both sides. So the rig's
  // positions come back into the bake's frame through the inverse of gltf.scene.matrixWorld,
  // exactly: nothing is fitted, and a constant offset in the bake is an error that shows.
  const toBake = new THREE.Matrix4();
  const partMatrix = new THREE.Matrix4();
  let compareError = null;
  let compareDetail = null;
  const rigPositions = (t, clipName) => {
    if (!rig) return null;
    if (rig.clipName !== clipName) {
      rig.mixer.stopAllAction();
      const clip = rig.clips.get(clipName);
      rig.action = clip ? rig.mixer.clipAction(clip).play() : null;
      rig.clipName = clipName;
    }
    if (!rig.action) return null;
    const source = bake.meta.clips.find((c) => c.name === clipName);
    rig.action.time = (source?.source_start ?? 0) + t;
    rig.mixer.update(0);
    rig.root.updateMatrixWorld(true);
    toBake.copy(rig.root.matrixWorld).invert();
    const out = [];
    const v = new THREE.Vector3();
    rig.morphed = [];
    for (const [k, m] of rig.parts.entries()) {
      // morph targets are not baked (bake warns): a rig part whose morphs are on differs by them
      if (m.morphTargetInfluences?.some((w) => w !== 0)) rig.morphed.push(bake.parts[k].name);
      partMatrix.multiplyMatrices(toBake, m.matrixWorld);
      const n = m.geometry.attributes.position.count;
      const arr = new Float32Array(3 * n);
      for (let i = 0; i < n; i++) {
        m.getVertexPosition(i, v); // skinned (and morphed) in the mesh's space, as three.js draws it
        v.applyMatrix4(partMatrix);
        arr[3 * i] = v.x;
        arr[3 * i + 1] = v.y;
        arr[3 * i + 2] = v.z;
      }
      out.push(arr);
    }
    return out;
  };
  const measure = (sceneTime) => {
    const p = single.getPlayback(0);
    const t = (sceneTime - p.start) * p.speed;
    const c = bake.clips[p.clip];
    const period = c.period || 1;
    const local = ((t % period) + period) % period;
    if (!rig) {
      compareError = rigError;
      compareDetail = null;
      return;
    }
    if (!rig.clips.has(c.name)) {
      compareError = `not compared: clip '${c.name}' is not in ${sourceFile}`;
      compareDetail = null;
      return;
    }
    const gpu = readSkinnedPositions(renderer, bake, [{ clip: p.clip, t: local, loop: true }]);
    const ref = rigPositions(local, c.name);
    // errors relative to each mesh's own diagonal, as bonevat verify reports them
    let worst = 0;
    let worstMesh = null;
    const perMesh = {};
    for (let k = 0; k < gpu.length; k++) {
      const ours = gpu[k].positions;
      const theirs = ref[k];
      const d = bake.parts[k].item.diagonal || diag;
      const colors = tintParts[k];
      let partWorst = 0;
      for (let i = 0; i < gpu[k].count; i++) {
        const dx = ours[3 * i] - theirs[3 * i];
        const dy = ours[3 * i + 1] - theirs[3 * i + 1];
        const dz = ours[3 * i + 2] - theirs[3 * i + 2];
        const e = Math.sqrt(dx * dx + dy * dy + dz * dz) / d;
        partWorst = Math.max(partWorst, e);
        const s = Math.min(1, e / 1e-3); // red at 1e-3 of the mesh's diagonal
        colors.setXYZ(i, 0.55 + 0.45 * s, 0.55 * (1 - s), 0.55 * (1 - s));
      }
      colors.needsUpdate = true;
      const name = bake.parts[k].name;
      perMesh[name] = Math.max(perMesh[name] ?? 0, partWorst);
      if (partWorst >= worst) [worst, worstMesh] = [partWorst, name];
    }
    // an open clip's last interval: the bake blends its last frame into its first (the loop),
    // while the rig holds its last pose there; the error then measures that seam, not the bake
    const wrap = !c.closed && c.frames > 1 && local > c.duration;
    compareError = worst;
    compareDetail = { clip: c.name, time: local, mesh: worstMesh, perMesh, wrap, morphed: [...new Set(rig.morphed)], fourOnly: rig.fourOnly };
  };

  // WebGPU: the bake's WGSL for the same instance, against WebGL2 and the rig (webgpu_probe.js)
  const webgpu = createWebGPUProbe({ bake, renderer, instance: single, diag, element: $("webgpu"), rig: rigPositions });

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
    if ($("compare").checked && (frames % 15 === 0 || $("pause").checked)) webgpu.update(sceneTime);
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
    const err =
      typeof compareError === "number"
        ? `max ${compareError.toExponential(2)} of the mesh's diagonal\n  ${compareDetail.mesh} · ${compareDetail.clip} ${compareDetail.time.toFixed(3)} s` +
          (compareDetail.wrap ? "\n  loop wrap: the bake blends the last\n  frame into the first; the rig holds\n  its last pose" : "") +
          (compareDetail.morphed.length ? `\n${wrapText(`  rig morph targets on (not baked): ${compareDetail.morphed.join(", ")}`, 36)}` : "") +
          (compareDetail.fourOnly.length ? `\n${wrapText(`  three.js skins ${compareDetail.fourOnly.join(", ")} with its first 4 influences only`, 36)}` : "")
        : wrapText(compareError ?? "—", 36);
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
      compare: compareDetail,
      programs: renderer.info.programs.length,
      stats: $("stats").textContent,
      webgpu: await webgpu.settle(sceneTime),
      webgpuText: $("webgpu").textContent,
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
