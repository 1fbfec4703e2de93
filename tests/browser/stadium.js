// A LodCrowd placed as the job says, updated for each of the job's cameras: per instance the
// bucket (mesh level, influences) its cell chose or null (culled), three.js's count of what it
// drew; then one instance's skinned positions read back through each bucket's material path, and
// the vertices of the prop attached to some instances' hand, read back through the prop's own
// socket path (instance texture, bv_bone_transform) for each holder the job names.
import * as THREE from "three";
import { loadBake } from "bonevat-three";
import { loadLods, LodCrowd, readLodPositions } from "bonevat-three/lod";

function toBase64(floats) {
  const bytes = new Uint8Array(floats.buffer, floats.byteOffset, floats.byteLength);
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

// The prop's vertices for each holder in `holders` at scene time `time`: one point per vertex and
// holder into a float target, drawn through prop.patch (the prop's socket path) with the holder's slot.
function readProp(renderer, crowd, prop, holders, time) {
  const n = prop.meshes[0].geometry.attributes.position.count;
  const geometry = new THREE.InstancedBufferGeometry();
  geometry.setAttribute("position", prop.meshes[0].geometry.attributes.position);
  geometry.setAttribute("normal", prop.meshes[0].geometry.attributes.normal);
  geometry.setAttribute("bv_instance", new THREE.InstancedBufferAttribute(Float32Array.from(holders, (i) => crowd.slotOf(i)), 1));
  geometry.instanceCount = holders.length;
  const material = prop.patch(new THREE.MeshBasicMaterial());
  const base = material.onBeforeCompile;
  material.onBeforeCompile = (shader, r) => {
    base.call(material, shader, r);
    const vs = shader.vertexShader;
    const end = vs.lastIndexOf("}");
    shader.vertexShader = vs.slice(0, end).replace("void main() {", "flat out vec3 bv_capture;\nvoid main() {") +
      `  bv_capture = transformed;
  gl_Position = vec4((vec2(float(gl_VertexID), float(gl_InstanceID)) + 0.5) / vec2(${n}.0, ${holders.length}.0) * 2.0 - 1.0, 0.0, 1.0);
  gl_PointSize = 1.0;
}
`;
    const fs = shader.fragmentShader;
    const fend = fs.lastIndexOf("}");
    shader.fragmentShader = fs.slice(0, fend).replace("void main() {", "flat in vec3 bv_capture;\nvoid main() {") + "  gl_FragColor = vec4(bv_capture, 1.0);\n}\n";
  };
  const key = material.customProgramCacheKey;
  material.customProgramCacheKey = () => `${key.call(material)}|propcapture:${n}:${holders.length}`;
  Object.assign(material, { depthTest: false, depthWrite: false, blending: THREE.NoBlending });
  const points = new THREE.Points(geometry, material);
  points.frustumCulled = false;
  const scene = new THREE.Scene();
  scene.add(points);
  const target = new THREE.WebGLRenderTarget(n, holders.length, { type: THREE.FloatType, format: THREE.RGBAFormat, minFilter: THREE.NearestFilter, magFilter: THREE.NearestFilter, depthBuffer: false });
  const previous = crowd.bake.time;
  crowd.bake.time = time;
  renderer.setRenderTarget(target);
  renderer.clear();
  renderer.render(scene, new THREE.OrthographicCamera());
  const pixels = new Float32Array(4 * n * holders.length);
  renderer.readRenderTargetPixels(target, 0, 0, n, holders.length, pixels);
  renderer.setRenderTarget(null);
  crowd.bake.time = previous;
  const positions = new Float32Array(3 * n * holders.length);
  for (let k = 0; k < n * holders.length; k++) positions.set(pixels.subarray(4 * k, 4 * k + 3), 3 * k);
  target.dispose();
  return { positions: toBase64(positions), drawMeshes: prop.meshes.length };
}

async function run() {
  const job = await (await fetch(new URLSearchParams(location.search).get("job"))).json();
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setSize(64, 64);
  // each array three.js creates a GL buffer from (bufferData), and that buffer
  const gl = renderer.getContext();
  const buffers = new Map();
  const bufferData = gl.bufferData.bind(gl);
  gl.bufferData = (target, data, ...rest) => {
    if (target === gl.ARRAY_BUFFER && ArrayBuffer.isView(data)) buffers.set(data, gl.getParameter(gl.ARRAY_BUFFER_BINDING));
    return bufferData(target, data, ...rest);
  };
  const bake = await loadBake(job.url);
  const crowd = new LodCrowd(bake, await loadLods(bake), job.matrices.length, { cellSize: job.cellSize });
  const m = new THREE.Matrix4();
  job.matrices.forEach((e, i) => crowd.setMatrixAt(i, m.fromArray(e)));
  for (const [i, p] of Object.entries(job.playback)) crowd.setPlayback(Number(i), p);
  const pr = job.prop;
  const propGeometry = new THREE.BufferGeometry();
  propGeometry.setAttribute("position", new THREE.BufferAttribute(new Float32Array(pr.points.flat()), 3));
  propGeometry.setAttribute("normal", new THREE.BufferAttribute(new Float32Array(pr.points.flat().map((_, k) => (k % 3 === 1 ? 1 : 0))), 3));
  propGeometry.setIndex(pr.triangles.flat());
  const prop = crowd.attach(new THREE.Mesh(propGeometry, new THREE.MeshStandardMaterial()), pr.bone, new THREE.Matrix4().fromArray(pr.offset), { instances: pr.instances });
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
    // what each draw instances: the first instanceCount entries of its slot attribute, as instances
    const instanceOf = new Int32Array(crowd.count);
    for (let i = 0; i < crowd.count; i++) instanceOf[crowd.slotOf(i)] = i;
    // read from the GL buffer the draw reads (not the attribute's array): the uploads are checked too
    const drawn = (mesh) => {
      const n = mesh.geometry.instanceCount;
      const got = new Float32Array(n);
      if (n) {
        gl.bindBuffer(gl.ARRAY_BUFFER, buffers.get(mesh.geometry.attributes.bv_instance.array));
        gl.getBufferSubData(gl.ARRAY_BUFFER, 0, got);
        gl.bindBuffer(gl.ARRAY_BUFFER, null);
      }
      return Array.from(got, (s) => instanceOf[s]);
    };
    const lists = crowd.buckets.map((b) => drawn(b.meshes[0]));
    const propLists = prop.meshes.map(drawn);
    const { calls, triangles, points, lines } = renderer.info.render;
    out.cameras.push({ levels, lists, propLists, stats, calls, triangles, points, lines, cellSize: crowd.cellSizeUsed });
  }
  const r = job.readback;
  for (const [level, influences] of out.buckets) {
    const parts = readLodPositions(renderer, crowd, r.instance, level, influences, r.time);
    out.readback.push({ level, influences, parts: parts.map((p) => ({ count: p.count, positions: toBase64(p.positions) })) });
  }
  out.props = readProp(renderer, crowd, prop, pr.readback, job.readback.time);
  renderer.dispose();
  return out;
}

window.__bonevat = run().catch((e) => ({ error: String(e.stack ?? e) }));
