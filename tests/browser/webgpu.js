// The bake's emitted shaders/bonevat.wgsl, as shipped, run by the browser's WebGPU through
// bonevat-three/webgpu (the module the viewer's WebGPU probe uses too): a compute pass calls
// bv_skin for every vertex of the bake and the skinned positions are read back for each case
// {clip, t, loop}.
import { loadBake } from "bonevat-three";
import { createWgslSkinner, requestWebGPU } from "bonevat-three/webgpu";

function toBase64(floats) {
  const bytes = new Uint8Array(floats.buffer, floats.byteOffset, floats.byteLength);
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

async function run() {
  const job = await (await fetch(new URLSearchParams(location.search).get("job"))).json();
  const gpu = await requestWebGPU();
  if (!gpu.device) return { error: `WebGPU: ${gpu.reason}` };
  const { adapter, device } = gpu;
  const errors = [];
  const out = { adapter: { vendor: adapter.info?.vendor, architecture: adapter.info?.architecture }, runs: [], errors };
  for (const run of job.runs) {
    const bake = await loadBake(run.url);
    let skinner;
    try {
      skinner = await createWgslSkinner(device, bake, { interpolate: run.interpolate });
    } catch (e) {
      return { error: String(e.message ?? e) };
    }
    const positions = await skinner.skin(run.cases);
    errors.push(...skinner.errors);
    out.runs.push({ id: run.id, parts: [{ count: skinner.n, positions: toBase64(positions) }] });
    skinner.destroy();
  }
  return out;
}

window.__bonevat = run();
