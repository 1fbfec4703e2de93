// Read back the skinned positions the browser's GPU computes through bonevat-three's patched
// materials: each vertex drawn as one point into a float render target (one texel per vertex, one
// block of rows per playback case, the cases as instances), its `transformed` position as colour.
import * as THREE from "three";
import { loadBake } from "bonevat-three";

const WIDTH = 1024;

// Wrap a patched material so that it writes object-space skinned positions instead of shading.
function capture(material, rowsPerCase) {
  const base = material.onBeforeCompile;
  const baseKey = material.customProgramCacheKey;
  material.onBeforeCompile = (shader, renderer) => {
    base.call(material, shader, renderer);
    const vs = shader.vertexShader;
    const end = vs.lastIndexOf("}");
    shader.vertexShader =
      vs.slice(0, vs.indexOf("void main() {")) +
      "out vec3 bv_capture;\n" +
      vs.slice(vs.indexOf("void main() {"), end) +
      `  bv_capture = transformed;
  int bv_id = gl_VertexID;
  vec2 bv_px = vec2(float(bv_id % ${WIDTH}), float(gl_InstanceID * ${rowsPerCase} + bv_id / ${WIDTH})) + 0.5;
  vec2 bv_size = vec2(${WIDTH}.0, float(${rowsPerCase}) * bv_cases);
  gl_Position = vec4(bv_px / bv_size * 2.0 - 1.0, 0.0, 1.0);
  gl_PointSize = 1.0;
}\n`;
    shader.vertexShader = shader.vertexShader.replace("void main() {", "uniform float bv_cases;\nvoid main() {");
    const fs = shader.fragmentShader;
    const fend = fs.lastIndexOf("}");
    shader.fragmentShader =
      fs.slice(0, fs.indexOf("void main() {")) +
      "in vec3 bv_capture;\n" +
      fs.slice(fs.indexOf("void main() {"), fend) +
      "  gl_FragColor = vec4(bv_capture, 1.0);\n}\n";
    shader.uniforms.bv_cases = material.userData.bvCases;
  };
  material.customProgramCacheKey = () => baseKey.call(material) + "|capture";
  material.depthTest = false;
  material.depthWrite = false;
  material.blending = THREE.NoBlending;
  material.needsUpdate = true;
  return material;
}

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
  const scene = new THREE.Scene();
  const camera = new THREE.OrthographicCamera();
  const out = { runs: [], renderer: gl.getParameter(gl.RENDERER), version: gl.getParameter(gl.VERSION) };
  const loaded = new Map();
  for (const run of job.runs) {
    const key = `${run.url}|${run.interpolate}`;
    if (!loaded.has(key)) loaded.set(key, await loadBake(run.url, { interpolate: run.interpolate }));
    const bake = loaded.get(key);
    const cases = run.cases;
    const parts = [];
    for (const part of bake.parts) {
      const count = part.geometry.attributes.position.count;
      const rows = Math.ceil(count / WIDTH);
      const geometry = new THREE.InstancedBufferGeometry();
      for (const [name, attr] of Object.entries(part.geometry.attributes)) geometry.setAttribute(name, attr);
      const playback = new Float32Array(4 * cases.length);
      cases.forEach((c, i) => playback.set([bake.clipIndex(c.clip), -c.t, 1, c.loop ? 1 : 0], 4 * i));
      geometry.setAttribute("bv_playback", new THREE.InstancedBufferAttribute(playback, 4));
      geometry.instanceCount = cases.length;
      const material = bake.patchMaterial(MATERIALS[run.material ?? "basic"]());
      material.userData.bvCases = { value: cases.length };
      capture(material, rows);
      const points = new THREE.Points(geometry, material);
      points.frustumCulled = false;
      const target = new THREE.WebGLRenderTarget(WIDTH, rows * cases.length, {
        type: THREE.FloatType,
        format: THREE.RGBAFormat,
        minFilter: THREE.NearestFilter,
        magFilter: THREE.NearestFilter,
        depthBuffer: false,
      });
      if (material.isMeshDistanceMaterial) {
        // three.js binds a distance material's light in its shadow pass only: give it one here
        renderer.properties.get(material).light = new THREE.PointLight();
      }
      bake.time = 0;
      scene.add(points);
      renderer.setRenderTarget(target);
      renderer.setClearColor(0x000000, 0);
      renderer.clear();
      renderer.render(scene, camera);
      const pixels = new Float32Array(4 * WIDTH * rows * cases.length);
      renderer.readRenderTargetPixels(target, 0, 0, WIDTH, rows * cases.length, pixels);
      renderer.setRenderTarget(null);
      scene.remove(points);
      // (case, row-major texels) → (case, vertex, xyz)
      const xyz = new Float32Array(cases.length * count * 3);
      for (let c = 0; c < cases.length; c++) {
        for (let v = 0; v < count; v++) {
          const src = 4 * (c * rows * WIDTH + v);
          xyz.set(pixels.subarray(src, src + 3), 3 * (c * count + v));
        }
      }
      parts.push({ count, positions: toBase64(xyz) });
      target.dispose();
      geometry.dispose();
      material.dispose();
    }
    out.runs.push({ id: run.id, parts, cacheKey: bake.cacheKey, rowOriginTop: bake.rowOriginTop });
  }
  renderer.dispose();
  return out;
}

window.__bonevat = run();
