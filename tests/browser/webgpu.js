// The bake's emitted shaders/bonevat.wgsl, as shipped, run by the browser's WebGPU: a compute
// pass calls bv_skin for every vertex of the bake (attributes as GLTFLoader reads the encoded GLB,
// the bone texture as EXRLoader reads the EXR, uploaded top-down as WebGPU addresses it) and the
// skinned positions are read back for each case {clip, t, loop}.
import { loadBake } from "bonevat-three";

const ENTRY = /* wgsl */ `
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

function toBase64(floats) {
  const bytes = new Uint8Array(floats.buffer, floats.byteOffset, floats.byteLength);
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

// Every part's vertices, concatenated in `bonevat eval`'s order, as vec4 arrays.
function vertexArrays(bake) {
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

function boneTexture(device, bake) {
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

async function run() {
  const job = await (await fetch(new URLSearchParams(location.search).get("job"))).json();
  if (!navigator.gpu) return { error: "navigator.gpu is missing (WebGPU not enabled)" };
  const adapter = await navigator.gpu.requestAdapter();
  if (!adapter) return { error: "no WebGPU adapter" };
  const device = await adapter.requestDevice();
  const errors = [];
  device.addEventListener("uncapturederror", (e) => errors.push(String(e.error?.message ?? e.error)));
  const out = { adapter: { vendor: adapter.info?.vendor, architecture: adapter.info?.architecture }, runs: [], errors };
  const layout = device.createBindGroupLayout({
    entries: [
      { binding: 0, visibility: GPUShaderStage.COMPUTE, buffer: { type: "uniform" } },
      { binding: 1, visibility: GPUShaderStage.COMPUTE, texture: { sampleType: "unfilterable-float" } },
      ...[2, 3, 4, 5].map((binding) => ({ binding, visibility: GPUShaderStage.COMPUTE, buffer: { type: "read-only-storage" } })),
      { binding: 6, visibility: GPUShaderStage.COMPUTE, buffer: { type: "storage" } },
    ],
  });
  for (const run of job.runs) {
    const bake = await loadBake(run.url);
    let wgsl = await (await fetch(`${run.url}${bake.meta.shaders.folder}/${bake.meta.shaders.wgsl}`)).text();
    if (!run.interpolate) wgsl = wgsl.replace("const BV_INTERPOLATE: bool = true;", "const BV_INTERPOLATE: bool = false;");
    const module = device.createShaderModule({ code: ENTRY + wgsl });
    const info = await module.getCompilationInfo();
    const messages = info.messages.filter((m) => m.type === "error").map((m) => `${m.lineNum}:${m.linePos} ${m.message}`);
    if (messages.length) return { error: `WGSL: ${messages.join("; ")}` };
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
    const positions = new Float32Array(run.cases.length * v.n * 3);
    for (let c = 0; c < run.cases.length; c++) {
      const k = run.cases[c];
      device.queue.writeBuffer(uniform, 0, new Float32Array([k.t, bake.clipIndex(k.clip), k.loop ? 1 : 0, v.n]));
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
    }
    out.runs.push({ id: run.id, parts: [{ count: v.n, positions: toBase64(positions) }] });
    [...inputs, result, read, uniform].forEach((b) => b.destroy());
    texture.destroy();
  }
  return out;
}

window.__bonevat = run();
