// bonevat-three/webgpu: run a bake's own shaders/bonevat.wgsl, as shipped, in the browser's WebGPU
// and read back what it computes: the skinned object-space positions of every vertex of the bake.
//
//   import { loadBake } from "bonevat-three";
//   import { requestWebGPU, createWgslSkinner } from "bonevat-three/webgpu";
//   const gpu = await requestWebGPU();               // { device, adapter } or { reason }
//   const bake = await loadBake("bakes/soldier/");
//   const skinner = await createWgslSkinner(gpu.device, bake);
//   const positions = await skinner.skin([{ clip: "Run", t: 0.37, loop: true }]);  // cases × n × 3
//
// The bake's WGSL library is not changed: a compute entry point is prepended that declares the
// texture binding the library reads (bv_bones) and calls bv_skin once per vertex. Its inputs are
// what bonevat-three loaded: the encoded GLB's attributes as GLTFLoader read them (every part, in
// `bonevat eval`'s vertex order) and the bone texture as EXRLoader read it, uploaded top-down as
// WebGPU addresses textures (row 0 = the EXR's first scanline), so BV_ROW_ORIGIN_TOP stays true.
// No three.js import: this module reads only the BonevatBake's fields.

export const WGSL_ENTRY = /* wgsl */ `
struct Params { time: f32, clip: f32, do_loop: f32, count: f32 }
@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var bv_bones: texture_2d<f32>;
@group(0) @binding(2) var<storage, read> in_pos: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> in_nrm: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> in_col: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> in_uv: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> out_pos: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= u32(params.count)) {
        return;
    }
    let s = bv_skin(in_pos[i].xyz, in_nrm[i].xyz, vec3<f32>(1.0, 0.0, 0.0), in_col[i], in_uv[i].xy, in_uv[i].zw,
                    i32(params.clip), params.time, params.do_loop > 0.5);
    out_pos[i] = vec4<f32>(s.position, 1.0);
}
`;

/**
 * The browser's WebGPU device: { adapter, device } or { reason } (no navigator.gpu, or no
 * adapter) — never throws and logs nothing, so a page can say so and go on with WebGL2.
 */
export async function requestWebGPU(options = {}) {
  if (typeof navigator === "undefined" || !navigator.gpu) return { reason: "not offered by this browser" };
  let adapter = null;
  try {
    adapter = await navigator.gpu.requestAdapter(options);
  } catch (e) {
    return { reason: `no adapter (${e?.message ?? e})` };
  }
  if (!adapter) return { reason: "not offered by this browser (no adapter)" };
  try {
    return { adapter, device: await adapter.requestDevice() };
  } catch (e) {
    return { reason: `no device (${e?.message ?? e})` };
  }
}

/** Every part's vertices, concatenated in `bonevat eval`'s order, as vec4 arrays. */
export function vertexArrays(bake) {
  const n = bake.parts.reduce((s, p) => s + p.geometry.attributes.position.count, 0);
  const pos = new Float32Array(4 * n);
  const nrm = new Float32Array(4 * n);
  const col = new Float32Array(4 * n);
  const uv = new Float32Array(4 * n);
  let o = 0;
  for (const part of bake.parts) {
    const a = part.geometry.attributes;
    for (let i = 0; i < a.position.count; i++, o++) {
      pos.set([a.position.getX(i), a.position.getY(i), a.position.getZ(i), 1], 4 * o);
      if (a.normal) nrm.set([a.normal.getX(i), a.normal.getY(i), a.normal.getZ(i), 0], 4 * o);
      col.set([a.bv_color.getX(i), a.bv_color.getY(i), a.bv_color.getZ(i), a.bv_color.getW(i)], 4 * o);
      const uv2 = a.bv_uv2 ? [a.bv_uv2.getX(i), a.bv_uv2.getY(i)] : [0, 0];
      uv.set([a.bv_uv1.getX(i), a.bv_uv1.getY(i), ...uv2], 4 * o);
    }
  }
  return { n, pos, nrm, col, uv };
}

/** The bone texture as a WebGPU texture, rows top-down (the EXR's scanline order). */
export function boneTexture(device, bake) {
  const { data, width, height } = bake.texture.image;
  const half = data instanceof Uint16Array;
  const texture = device.createTexture({
    size: [width, height],
    format: half ? "rgba16float" : "rgba32float",
    usage: GPUTextureUsage.TEXTURE_BINDING | GPUTextureUsage.COPY_DST,
  });
  // EXRLoader stored the rows bottom-up; WebGPU's row 0 is the EXR's first scanline (top-down)
  const line = 4 * width;
  const rows = new data.constructor(data.length);
  const stored = bake.rowOriginTop;
  for (let y = 0; y < height; y++) {
    const from = (stored ? y : height - 1 - y) * line;
    rows.set(data.subarray(from, from + line), y * line);
  }
  device.queue.writeTexture({ texture }, rows, { bytesPerRow: line * (half ? 2 : 4) }, [width, height]);
  return texture;
}

/** The bake's WGSL as shipped (shaders/bonevat.wgsl beside bonevat.json). */
export async function fetchWgsl(bake, get = globalThis.fetch.bind(globalThis)) {
  const url = `${bake.url.endsWith("/") ? bake.url : bake.url + "/"}${bake.meta.shaders.folder}/${bake.meta.shaders.wgsl}`;
  const response = await get(url);
  if (!response.ok) throw new Error(`bonevat: ${url}: HTTP ${response.status}`);
  return response.text();
}

/**
 * A compute pipeline that runs `wgsl` (default: the bake's shaders/bonevat.wgsl, fetched) over
 * every vertex of `bake`. options.interpolate = false switches the library's frame interpolation
 * off (the one constant a bake's WGSL leaves to the caller); by default the WGSL runs unchanged.
 * Returns { n, errors, skin(cases) → Promise<Float32Array(cases × n × 3)>, destroy() }; a WGSL
 * compilation error throws, naming line and column.
 */
export async function createWgslSkinner(device, bake, { wgsl, interpolate = true } = {}) {
  if (!bake.meta.shaders?.wgsl) throw new Error(`bonevat: bake "${bake.meta.name}" ships no WGSL`);
  let code = wgsl ?? (await fetchWgsl(bake));
  if (!interpolate) code = code.replace("const BV_INTERPOLATE: bool = true;", "const BV_INTERPOLATE: bool = false;");
  const errors = [];
  const onError = (e) => errors.push(String(e.error?.message ?? e.error));
  device.addEventListener("uncapturederror", onError);
  const module = device.createShaderModule({ code: WGSL_ENTRY + code });
  const info = await module.getCompilationInfo();
  const messages = info.messages.filter((m) => m.type === "error").map((m) => `${m.lineNum}:${m.linePos} ${m.message}`);
  if (messages.length) {
    device.removeEventListener("uncapturederror", onError);
    throw new Error(`WGSL: ${messages.join("; ")}`);
  }
  const layout = device.createBindGroupLayout({
    entries: [
      { binding: 0, visibility: GPUShaderStage.COMPUTE, buffer: { type: "uniform" } },
      { binding: 1, visibility: GPUShaderStage.COMPUTE, texture: { sampleType: "unfilterable-float" } },
      ...[2, 3, 4, 5].map((binding) => ({ binding, visibility: GPUShaderStage.COMPUTE, buffer: { type: "read-only-storage" } })),
      { binding: 6, visibility: GPUShaderStage.COMPUTE, buffer: { type: "storage" } },
    ],
  });
  const pipeline = device.createComputePipeline({
    layout: device.createPipelineLayout({ bindGroupLayouts: [layout] }),
    compute: { module, entryPoint: "main" },
  });
  const v = vertexArrays(bake);
  const storage = (array) => {
    const b = device.createBuffer({ size: array.byteLength, usage: GPUBufferUsage.STORAGE | GPUBufferUsage.COPY_DST });
    device.queue.writeBuffer(b, 0, array);
    return b;
  };
  const inputs = [v.pos, v.nrm, v.col, v.uv].map(storage);
  const texture = boneTexture(device, bake);
  const size = 16 * v.n;
  const result = device.createBuffer({ size, usage: GPUBufferUsage.STORAGE | GPUBufferUsage.COPY_SRC });
  const read = device.createBuffer({ size, usage: GPUBufferUsage.MAP_READ | GPUBufferUsage.COPY_DST });
  const uniform = device.createBuffer({ size: 16, usage: GPUBufferUsage.UNIFORM | GPUBufferUsage.COPY_DST });
  const bind = device.createBindGroup({
    layout,
    entries: [
      { binding: 0, resource: { buffer: uniform } },
      { binding: 1, resource: texture.createView() },
      ...inputs.map((buffer, k) => ({ binding: 2 + k, resource: { buffer } })),
      { binding: 6, resource: { buffer: result } },
    ],
  });
  let busy = Promise.resolve();
  const skinOne = async (k, positions, c) => {
    const clip = bake.clipIndex(k.clip ?? 0);
    device.queue.writeBuffer(uniform, 0, new Float32Array([k.t ?? 0, clip, k.loop === false ? 0 : 1, v.n]));
    const encoder = device.createCommandEncoder();
    const pass = encoder.beginComputePass();
    pass.setPipeline(pipeline);
    pass.setBindGroup(0, bind);
    pass.dispatchWorkgroups(Math.ceil(v.n / 64));
    pass.end();
    encoder.copyBufferToBuffer(result, 0, read, 0, size);
    device.queue.submit([encoder.finish()]);
    await read.mapAsync(GPUMapMode.READ);
    const got = new Float32Array(read.getMappedRange().slice(0));
    read.unmap();
    for (let i = 0; i < v.n; i++) positions.set(got.subarray(4 * i, 4 * i + 3), 3 * (c * v.n + i));
  };
  return {
    n: v.n,
    errors,
    /** Skinned positions for each case {clip (name or index), t (clip-local seconds), loop}. */
    skin(cases) {
      const positions = new Float32Array(cases.length * v.n * 3);
      const job = busy.then(async () => {
        for (let c = 0; c < cases.length; c++) await skinOne(cases[c], positions, c);
        return positions;
      });
      busy = job.catch(() => {}); // one readback buffer: calls run one after another
      return job;
    },
    destroy() {
      [...inputs, result, read, uniform].forEach((b) => b.destroy());
      texture.destroy();
      device.removeEventListener("uncapturederror", onError);
    },
  };
}
