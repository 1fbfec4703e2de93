// Sockets in the browser: the prop vertices bonevat-three's socket material puts on the GPU
// (patchSocketMaterial, the bake's bv_bone_transform; one point per vertex and case into a float
// render target), and the CPU matrices of boneTransform, crowd.boneMatrixAt and bake.boneMatrixAt,
// for the test to compare with bonevat.decode.bone_transform. A run marked `shipped` imports the
// modules the bake folder carries (shaders/bonevat_three.js, bonevat-sockets.js, bonevat-lod.js)
// instead of the package's.
import * as THREE from "three";
import * as packaged from "bonevat-three";
import * as packagedSockets from "bonevat-three/sockets";

function toBase64(floats) {
  const bytes = new Uint8Array(floats.buffer, floats.byteOffset, floats.byteLength);
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

// The socket material rewritten to write each prop vertex's object-space position (`transformed`)
// of case c (the instance) into texel (vertex, c) of a float target.
function capture(material, points, cases) {
  const base = material.onBeforeCompile;
  const baseKey = material.customProgramCacheKey;
  material.onBeforeCompile = (shader, renderer) => {
    base.call(material, shader, renderer);
    const vs = shader.vertexShader;
    const end = vs.lastIndexOf("}");
    const main = vs.indexOf("void main() {");
    shader.vertexShader = vs.slice(0, main) + "flat out vec3 bv_capture;\n" + vs.slice(main, end) +
      `  bv_capture = transformed;
  vec2 bv_px = vec2(float(gl_VertexID), float(gl_InstanceID)) + 0.5;
  gl_Position = vec4(bv_px / vec2(${points}.0, ${cases}.0) * 2.0 - 1.0, 0.0, 1.0);
  gl_PointSize = 1.0;
}
`;
    const fs = shader.fragmentShader;
    const fmain = fs.indexOf("void main() {");
    const fend = fs.lastIndexOf("}");
    shader.fragmentShader = fs.slice(0, fmain) + "flat in vec3 bv_capture;\n" + fs.slice(fmain, fend) +
      "  gl_FragColor = vec4(bv_capture, 1.0);\n}\n";
  };
  material.customProgramCacheKey = () => `${baseKey.call(material)}|capture:${points}:${cases}`;
  material.depthTest = false;
  material.depthWrite = false;
  material.blending = THREE.NoBlending;
  return material;
}

async function runOne(renderer, run) {
  const [three, sockets, lod] = run.shipped
    ? await Promise.all(["bonevat_three.js", "bonevat-sockets.js", "bonevat-lod.js"].map((f) => import(`${run.url}shaders/${f}`)))
    : [packaged, packagedSockets, null];
  const { boneTransform, patchSocketMaterial } = sockets;
  const bake = await three.loadBake(run.url, { interpolate: run.interpolate });
  const offset = new THREE.Matrix4().fromArray(run.offset);
  const n = run.points.length;
  // GPU: one instance per case, its playback (clip, start -t, speed 1, loop) at time 0
  const geometry = new THREE.InstancedBufferGeometry();
  geometry.setAttribute("position", new THREE.BufferAttribute(new Float32Array(run.points.flat()), 3));
  geometry.setAttribute("normal", new THREE.BufferAttribute(new Float32Array(3 * n).fill(0).map((_, i) => (i % 3 === 1 ? 1 : 0)), 3));
  const playback = new Float32Array(4 * run.cases.length);
  run.cases.forEach((c, i) => playback.set([bake.clipIndex(c.clip), -c.t, 1, c.loop ? 1 : 0], 4 * i));
  geometry.setAttribute("bv_playback", new THREE.InstancedBufferAttribute(playback, 4));
  geometry.instanceCount = run.cases.length;
  const material = patchSocketMaterial(bake, new THREE.MeshBasicMaterial());
  material.userData.bvSocket = { bv_socket_bone: { value: bake.meta.bones.findIndex((b) => b.name === run.bone) }, bv_socket_offset: { value: offset } };
  capture(material, n, run.cases.length);
  const scene = new THREE.Scene();
  const pointsObject = new THREE.Points(geometry, material);
  pointsObject.frustumCulled = false;
  scene.add(pointsObject);
  const target = new THREE.WebGLRenderTarget(n, run.cases.length, {
    type: THREE.FloatType, format: THREE.RGBAFormat, minFilter: THREE.NearestFilter, magFilter: THREE.NearestFilter, depthBuffer: false,
  });
  bake.time = 0;
  renderer.setRenderTarget(target);
  renderer.clear();
  renderer.render(scene, new THREE.OrthographicCamera());
  const pixels = new Float32Array(4 * n * run.cases.length);
  renderer.readRenderTargetPixels(target, 0, 0, n, run.cases.length, pixels);
  renderer.setRenderTarget(null);
  const gpu = new Float32Array(3 * n * run.cases.length);
  for (let i = 0; i < n * run.cases.length; i++) gpu.set(pixels.subarray(4 * i, 4 * i + 3), 3 * i);
  // CPU: boneTransform per case; boneMatrixAt per crowd instance at the scene time
  const cpu = run.cases.map((c) => boneTransform(bake, run.bone, c.clip, c.t, c.loop).elements);
  const crowd = bake.createCrowd(run.instances.length);
  run.instances.forEach((p, i) => {
    crowd.setPlayback(i, { clip: p.clip, start: p.start, speed: p.speed, loop: p.loop });
    crowd.setMatrixAt(i, new THREE.Matrix4().fromArray(p.matrix));
  });
  const world = run.instances.map((_, i) => crowd.boneMatrixAt(i, run.bone, run.time, offset).elements);
  const worldBake = run.instances.map((p) =>
    bake.boneMatrixAt({ ...p, matrix: new THREE.Matrix4().fromArray(p.matrix) }, run.bone, run.time, offset).elements,
  );
  const prop = crowd.attach(new THREE.Mesh(new THREE.BoxGeometry(0.1, 0.1, 0.1), new THREE.MeshStandardMaterial()), run.bone, offset);
  const sharesCrowd = prop.parent === crowd && prop.instanceMatrix === crowd.meshes[0].instanceMatrix && prop.geometry.attributes.bv_playback === crowd.playback;
  let lodWorld = null;
  if (lod) {
    // the bake folder's LOD crowd (its bonevat-lod.js and the bonevat-sockets.js beside it)
    const lodCrowd = new lod.LodCrowd(bake, await lod.loadLods(bake), run.instances.length);
    run.instances.forEach((p, i) => {
      lodCrowd.setPlayback(i, { clip: p.clip, start: p.start, speed: p.speed, loop: p.loop });
      lodCrowd.setMatrixAt(i, new THREE.Matrix4().fromArray(p.matrix));
    });
    lodWorld = run.instances.map((_, i) => lodCrowd.boneMatrixAt(i, run.bone, run.time, offset).elements);
  }
  target.dispose();
  return { id: run.id, gpu: toBase64(gpu), cpu, world, worldBake, lodWorld, sharesCrowd, propCount: prop.count, packaged: three === packaged && sockets === packagedSockets };
}

async function run() {
  const job = await (await fetch(new URLSearchParams(location.search).get("job"))).json();
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setSize(16, 16);
  const out = { runs: [] };
  for (const r of job.runs) out.runs.push(await runOne(renderer, r));
  renderer.dispose();
  return out;
}

window.__bonevat = run().catch((e) => ({ error: String(e && e.stack ? e.stack : e) }));
