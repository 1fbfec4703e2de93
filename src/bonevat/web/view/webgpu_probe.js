// The viewer's WebGPU probe: the bake's own shaders/bonevat.wgsl, unchanged, run in the browser's
// WebGPU (bonevat-three/webgpu) for the compared instance's clip and time, read back and measured
// against what three.js (WebGL2, the bake's GLSL) computes for the same instance — the same math
// from the same texture, so they agree to float32 rounding — and against the source rig, as the
// compare view measures the bone VAT. Without WebGPU it says so in the panel and stays out of the way.
import { readSkinnedPositions } from "bonevat-three";
import { createWgslSkinner, requestWebGPU } from "bonevat-three/webgpu";

/** Largest distance between a part's vertices in two position arrays, over its diagonal. */
function partDistance(a, b, offset, count, diagonal) {
  let worst = 0;
  for (let i = 3 * offset; i < 3 * (offset + count); i += 3) {
    const dx = a[i] - b[i];
    const dy = a[i + 1] - b[i + 1];
    const dz = a[i + 2] - b[i + 2];
    worst = Math.max(worst, dx * dx + dy * dy + dz * dz);
  }
  return Math.sqrt(worst) / diagonal;
}

const concat = (arrays) => {
  const out = new Float32Array(arrays.reduce((n, a) => n + a.length, 0));
  let o = 0;
  for (const a of arrays) {
    out.set(a, o);
    o += a.length;
  }
  return out;
};

/**
 * options: bake, renderer (the WebGL2 renderer), instance (the compared crowd, instance 0),
 * diag (the diagonal of a part without its own), element (where the probe writes its lines),
 * rig(t, clipName) → the source rig's positions, one Float32Array per part of the bake in the
 * bake's frame (the compare view's), or null where the source is not compared.
 * Returns { update(sceneTime), settle(sceneTime) → Promise<result> }; result: { offered, reason,
 * adapter, clip, t, webgl, rig, errors }: webgl and rig the largest distances over the parts,
 * each part's over its mesh's diagonal (as the compare view and bonevat verify report them).
 */
export function createWebGPUProbe({ bake, renderer, instance, diag, element, rig }) {
  const state = { offered: null, reason: null, adapter: null, errors: [] };
  let skinner = null;
  let running = null; // the measurement in flight (or the last one)
  let lastKey = null;
  const show = (text) => {
    if (element) element.textContent = text;
  };
  show("WebGPU: …");
  const ready = (async () => {
    const gpu = await requestWebGPU();
    if (!gpu.device) {
      Object.assign(state, { offered: false, reason: gpu.reason });
      show(`WebGPU: ${gpu.reason}`);
      return;
    }
    state.offered = true;
    state.adapter = [gpu.adapter.info?.vendor, gpu.adapter.info?.architecture].filter(Boolean).join(" ") || "adapter";
    try {
      skinner = await createWgslSkinner(gpu.device, bake, { interpolate: bake.interpolate });
      show(`WebGPU (${state.adapter}): ready`);
    } catch (e) {
      state.reason = String(e.message ?? e);
      show(`WebGPU: ${state.reason}`);
    }
  })();

  // the compared instance's clip and clip-local time, as the compare view computes them
  const current = (sceneTime) => {
    const p = instance.getPlayback(0);
    const t = (sceneTime - p.start) * p.speed;
    const period = bake.clips[p.clip].period || 1;
    return { clip: p.clip, t: ((t % period) + period) % period };
  };

  const measure = async ({ clip, t }) => {
    const cases = [{ clip, t, loop: true }];
    // WebGL2 and the rig now, synchronously, at the same inputs; WebGPU answers later
    const webgl = concat(readSkinnedPositions(renderer, bake, cases).map((g) => g.positions));
    const ref = rig ? rig(t, bake.clips[clip].name) : null;
    const theirs = ref && ref.length === bake.parts.length ? concat(ref) : null;
    const webgpu = await skinner.skin(cases);
    const result = { clip: bake.clips[clip].name, t, webgl: 0, rig: theirs && theirs.length === webgpu.length ? 0 : null };
    let offset = 0;
    for (const part of bake.parts) {
      const count = part.geometry.attributes.position.count;
      const d = part.item.diagonal || diag;
      result.webgl = Math.max(result.webgl, partDistance(webgpu, webgl, offset, count, d));
      if (result.rig !== null) result.rig = Math.max(result.rig, partDistance(webgpu, theirs, offset, count, d));
      offset += count;
    }
    state.errors = [...skinner.errors];
    Object.assign(state, { last: result });
    const rigText = result.rig === null ? "not compared" : `max ${result.rig.toExponential(2)} of the mesh's diagonal`;
    show(
      `WebGPU (${state.adapter}) vs WebGL2:\n  max ${result.webgl.toExponential(2)} of the mesh's diagonal\n` +
        `rig vs WebGPU:\n  ${rigText}`,
    );
    return result;
  };

  let busy = false;
  const run = (sceneTime) => {
    const now = current(sceneTime);
    const key = `${now.clip}:${now.t}`;
    if (key === lastKey) return running;
    lastKey = key;
    busy = true;
    running = measure(now)
      .catch((e) => {
        state.reason = String(e.message ?? e);
        show(`WebGPU: ${state.reason}`);
      })
      .finally(() => (busy = false));
    return running;
  };

  const report = () => ({
    offered: state.offered,
    reason: state.reason,
    adapter: state.adapter,
    errors: state.errors,
    ...(state.last ?? {}),
  });

  return {
    /** Measure again at this scene time when the last measurement is done (and the time moved). */
    update(sceneTime) {
      if (skinner && !busy) run(sceneTime);
    },
    /** Wait for WebGPU (or for knowing it is missing), measure at this scene time, report. */
    async settle(sceneTime) {
      await ready;
      if (skinner && sceneTime !== undefined) {
        if (running) await running;
        await run(sceneTime);
      }
      return report();
    },
  };
}
