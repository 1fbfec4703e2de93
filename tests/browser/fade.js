// Cross-fades in bonevat-three read back from the GPU: held blends (readSkinnedPositions with `to`
// cases, joint space through the pose pass or mesh space), a crowd's timed crossFade before, during
// and after the fade (readCrowdPositions), and the errors bad fades throw. The test compares the
// positions with the decoder.
import * as THREE from "three";
import { loadBake, readCrowdPositions, readSkinnedPositions } from "bonevat-three";

function toBase64(floats) {
  const bytes = new Uint8Array(floats.buffer, floats.byteOffset, floats.byteLength);
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

const parts = (ps) => ps.map((p) => ({ count: p.count, positions: toBase64(p.positions) }));

function thrown(f) {
  try {
    f();
  } catch (e) {
    return String(e.message ?? e);
  }
  return null;
}

// A crowd of one instance per schedule step: instance i plays `from`, crossFades to `to` at scene
// time `at` over `duration`; positions read at each of `times`, with the instance's state.
function timedFade(renderer, bake, job) {
  const crowd = bake.createCrowd(1);
  const steps = [];
  crowd.setPlayback(0, job.from);
  bake.time = job.at;
  crowd.crossFade(0, job.fade);
  for (const time of job.times) {
    bake.time = time;
    const positions = readCrowdPositions(renderer, crowd, 1);
    steps.push({ time, playback: crowd.getPlayback(0), fading: crowd.getFade(0) !== null, slots: bake.poses.used, parts: parts(positions) });
  }
  crowd.dispose();
  return steps;
}

function badInputs(bake, other) {
  const crowd = bake.createCrowd(2);
  const clip = bake.clips[bake.clips.length - 1].name;
  const out = {
    weight_above: thrown(() => crowd.holdBlend(0, { to: clip, weight: 1.5 })),
    weight_below: thrown(() => crowd.holdBlend(0, { to: clip, weight: -0.25 })),
    weight_nan: thrown(() => crowd.holdBlend(0, { to: clip, weight: NaN })),
    duration_zero: thrown(() => crowd.crossFade(0, { to: clip, duration: 0 })),
    unknown_clip: thrown(() => crowd.crossFade(0, { to: "NoSuchClip", duration: 1 })),
    other_skeleton: thrown(() => crowd.crossFade(0, { to: other.clips[0].name, bake: other, duration: 1 })),
    same_skeleton_other_bake: thrown(() => crowd.crossFade(0, { to: bake.clips[0].name, bake: { meta: bake.meta, clips: bake.clips }, duration: 1 })),
    space: thrown(() => crowd.crossFade(0, { to: clip, duration: 1, space: "world" })),
  };
  // a bake whose bonevat.json lost bones[].bind: the joint-space fade is refused, the mesh-space one runs
  const stale = Object.create(bake);
  stale.meta = { ...bake.meta, bones: bake.meta.bones.map(({ bind, ...b }) => b) };
  stale._poses = null;
  stale.createCrowd = bake.createCrowd;
  const staleCrowd = stale.createCrowd(1);
  out.no_bind = thrown(() => staleCrowd.crossFade(0, { to: clip, duration: 1 }));
  out.no_bind_mesh = thrown(() => staleCrowd.crossFade(0, { to: clip, duration: 1, space: "mesh" }));
  out.slots_after_errors = bake.poses.used;
  crowd.dispose();
  staleCrowd.dispose();
  return out;
}

async function run() {
  const job = await (await fetch(new URLSearchParams(location.search).get("job"))).json();
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setSize(64, 64);
  const gl = renderer.getContext();
  const out = { runs: [], renderer: gl.getParameter(gl.RENDERER), colorBufferFloat: gl.getExtension("EXT_color_buffer_float") !== null };
  const loaded = new Map();
  const load = async (url, interpolate = true) => {
    const key = `${url}|${interpolate}`;
    if (!loaded.has(key)) loaded.set(key, await loadBake(url, { interpolate }));
    return loaded.get(key);
  };
  for (const run of job.runs) {
    const t0 = performance.now();
    const bake = await load(run.url, run.interpolate ?? true);
    const result = { id: run.id, loadMs: performance.now() - t0 };
    if (run.cases) result.parts = parts(readSkinnedPositions(renderer, bake, run.cases));
    if (run.timed) result.timed = timedFade(renderer, bake, run.timed);
    if (run.bad) result.bad = badInputs(bake, await load(run.bad.other));
    result.slotsLeft = bake.poses.used;
    result.ms = performance.now() - t0;
    out.runs.push(result);
  }
  renderer.dispose();
  return out;
}

window.__bonevat = run();
