// JS CPU ms per frame and draw calls of one crowd of N characters drawn (a) by bonevat-babylon
// (loadBonevat: thin instances, the bake's GLSL in the source materials), (b) by Babylon's own
// BakedVertexAnimationManager (its VertexAnimationBaker's texture, thin instances with the
// per-instance bakedVertexAnimationSettingsInstanced vec4), same character, clips, grid, camera;
// every instance on its own clip and phase, skinned by the GPU every frame.
// Per frame, timed on the page's thread: the clock advanced (bonevat: crowd.time; Babylon:
// manager.time) and scene.render(). Both contenders are set up (each on its own engine and
// canvas), then their frames interleave, back to back, without waiting for the GL: SwiftShader
// (WebGL2 on the CPU here) takes seconds to draw one frame of thousands of characters, the page's
// thread does not wait for it unless a call asks the GL for an answer (profile=1 names such calls),
// and what it is still drawing shares the cores with both contenders alike.
// With draw=N1,N2 only the frames of those counts are sent to the GL: at the others the context's
// draw* calls are counted and dropped (the page's thread does all the rest of its frame).
// Draw calls: Babylon's SceneInstrumentation and, beside it, the page's own count of the
// context's draw* calls during scene.render().
// Query: ?glb=URL&bake=URL&clips=[...]&counts=1000,5000&frames=10&warmup=3&draw=100
//        &discard=1 (GL_RASTERIZER_DISCARD: the same calls, nothing rasterized) &sync=1 (wait for the
//        GL after every frame, untimed: frame_ms) &profile=1 (every WebGL call of a frame timed)
import { BakedVertexAnimationManager } from "@babylonjs/core/BakedVertexAnimation/bakedVertexAnimationManager.js";
import { ArcRotateCamera } from "@babylonjs/core/Cameras/arcRotateCamera.js";
import { HemisphericLight } from "@babylonjs/core/Lights/hemisphericLight.js";
import { Matrix, Vector3 } from "@babylonjs/core/Maths/math.vector.js";
import { SceneInstrumentation } from "@babylonjs/core/Instrumentation/sceneInstrumentation.js";
import { loadBonevat } from "bonevat-babylon";
import { bakeBabylonVat, createScene, loadCharacter } from "/tests/babylon_vat.js";

const query = new URLSearchParams(location.search);
const counts = (query.get("counts") ?? "1000,5000").split(",").map(Number);
const frames = Number(query.get("frames") ?? 10);
const warmup = Number(query.get("warmup") ?? 3);
const clips = JSON.parse(query.get("clips"));

function median(a) {
  const s = [...a].sort((x, y) => x - y);
  return s.length % 2 ? s[(s.length - 1) >> 1] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
}

// instance i: on a square grid `spacing` apart, centred on the origin; clip i mod (clips with
// motion), phase spread over the clip
function grid(n, spacing) {
  const side = Math.ceil(Math.sqrt(n));
  return (i) => Matrix.Translation(((i % side) - side / 2) * spacing, 0, (Math.floor(i / side) - side / 2) * spacing);
}

function stage(scene, n, spacing, height) {
  new HemisphericLight("sky", new Vector3(0, 1, 0), scene);
  const side = Math.ceil(Math.sqrt(n)) * spacing;
  const camera = new ArcRotateCamera("camera", -Math.PI / 3, Math.PI / 3, side * 1.1, new Vector3(0, height / 2, 0), scene);
  camera.minZ = height * 0.05;
  camera.maxZ = side * 10;
  scene.activeCamera = camera;
}

const discard = query.get("discard") === "1";
const sync = query.get("sync") === "1";
const profile = query.get("profile") === "1";
// the counts whose frames are sent to the GL (default: all); at the others the context's draw
// calls are counted and not sent: SwiftShader shades nothing, the page does the rest of its frame
const sentCounts = query.has("draw") ? query.get("draw").split(",").filter(Boolean).map(Number) : counts;
const DRAWS = ["drawArrays", "drawElements", "drawArraysInstanced", "drawElementsInstanced", "drawRangeElements"];

// The context's methods wrapped on the context object (Babylon calls them through it): draw* calls
// counted; with profile, every call's time summed per method into glMs.
function instrument(gl, send) {
  const counter = { draws: 0, glMs: {} };
  const proto = Object.getPrototypeOf(gl);
  for (const name of Object.getOwnPropertyNames(proto)) {
    const desc = Object.getOwnPropertyDescriptor(proto, name);
    if (typeof desc.value !== "function" || name === "constructor") continue;
    const fn = desc.value;
    const draw = DRAWS.includes(name);
    if (profile) {
      gl[name] = function (...args) {
        if (draw) counter.draws++;
        const t = performance.now();
        const r = draw && !send ? undefined : fn.apply(gl, args);
        counter.glMs[name] = (counter.glMs[name] ?? 0) + performance.now() - t;
        return r;
      };
    } else if (draw) {
      gl[name] = function (...args) {
        counter.draws++;
        return send ? fn.apply(gl, args) : undefined;
      };
    }
  }
  return counter;
}

// The contenders' frames interleaved (frame f of each, in turn), back to back: SwiftShader, still
// drawing what the page submitted earlier, shares the cores with both alike.
async function timeFrames(contenders) {
  const pixel = new Uint8Array(4);
  for (const c of contenders) {
    c.gl = c.scene.getEngine()._gl;
    c.sent = sentCounts.includes(c.n);
    c.counter = instrument(c.gl, c.sent);
    c.instrumentation = new SceneInstrumentation(c.scene);
    c.instrumentation.captureFrameTime = false;
    await c.scene.whenReadyAsync();
    c.gl.readPixels(0, 0, 1, 1, c.gl.RGBA, c.gl.UNSIGNED_BYTE, pixel); // its uploads done
    c.setup_ms = performance.now() - c.setupStart;
    if (discard) c.gl.enable(c.gl.RASTERIZER_DISCARD); // Babylon's WebGL engine never sets this state
    Object.assign(c, { cpu: [], adv: [], frameMs: [], calls: [], draws: [], perMethod: {} });
  }
  for (let f = 0; f < warmup + frames; f++) {
    for (const c of contenders) {
      const { counter, gl } = c;
      for (const k in counter.glMs) delete counter.glMs[k];
      counter.draws = 0;
      const t0 = performance.now();
      c.advance(f / 30);
      const ta = performance.now();
      c.scene.render();
      const t1 = performance.now();
      const drawn = c.instrumentation.drawCallsCounter.current;
      const own = counter.draws;
      if (f >= warmup && profile) {
        let all = 0;
        for (const [k, v] of Object.entries(counter.glMs)) {
          (c.perMethod[k] ??= []).push(v);
          all += v;
        }
        (c.perMethod["(all GL calls)"] ??= []).push(all);
        (c.perMethod["(render outside GL calls)"] ??= []).push(t1 - ta - all);
      }
      if (sync) gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
      const t2 = performance.now();
      if (f >= warmup) {
        c.cpu.push(t1 - t0);
        c.adv.push(ta - t0);
        c.frameMs.push(t2 - t0);
        c.calls.push(drawn);
        c.draws.push(own);
      }
    }
  }
  return contenders.map((c) => {
    c.instrumentation.dispose();
    const out = {
      n: c.n,
      contender: c.contender,
      cpu_ms: median(c.cpu),
      cpu_min_ms: Math.min(...c.cpu),
      cpu_max_ms: Math.max(...c.cpu),
      advance_ms: median(c.adv),
      frame_ms: sync ? median(c.frameMs) : null,
      calls: median(c.calls),
      gl_draws: median(c.draws),
      frames,
      draws_sent: c.sent,
      cpu_all: c.cpu,
      setup_ms: c.setup_ms,
      gl_ms: Object.fromEntries(
        Object.entries(c.perMethod).map(([k, v]) => [k, { ms: median(v), max: Math.max(...v), frames: v.length }]),
      ),
      ...c.extra,
    };
    c.scene.dispose();
    c.scene.getEngine().dispose();
    return out;
  });
}

const moving = clips.filter((c) => c.frames > 1);

async function bonevatSetup(canvas, n) {
  const setupStart = performance.now();
  const { scene } = createScene(canvas);
  const crowd = await loadBonevat(scene, query.get("bake"), { count: n });
  const box = crowd.bake.meta.meshes.items[0].bounds[0];
  const height = box.max[1] - box.min[1];
  const place = grid(n, height * 0.8);
  for (let i = 0; i < n; i++) {
    place(i).copyToArray(crowd.matrices, 16 * i);
    const c = moving[i % moving.length];
    crowd.setPlayback(i, { clip: c.name, start: -((i * 0.37) % (c.frames / c.rate)), speed: 1, loop: true });
  }
  crowd.count = n; // the matrices written above: bounds and buffers refreshed once
  for (const m of crowd.meshes) m.thinInstanceBufferUpdated("matrix");
  stage(scene, n, height * 0.8, height);
  const advance = (t) => {
    crowd.time = t;
  };
  return { n, contender: "bonevat-babylon", scene, advance, setupStart, extra: {} };
}

async function babylonSetup(canvas, n) {
  const setupStart = performance.now();
  const { scene } = createScene(canvas);
  const character = await loadCharacter(scene, query.get("glb"));
  const vat = bakeBabylonVat(scene, character, clips, { half: query.get("half") === "1" });
  const manager = new BakedVertexAnimationManager(scene);
  manager.texture = vat.texture;
  const mesh0 = character.meshes[0];
  mesh0.refreshBoundingInfo();
  const ext = mesh0.getBoundingInfo().boundingBox.extendSize;
  const height = ext.y * 2;
  const place = grid(n, height * 0.8);
  const matrices = new Float32Array(16 * n);
  const settings = new Float32Array(4 * n);
  const rows = vat.rows.filter((r, k) => clips[k].frames > 1);
  for (let i = 0; i < n; i++) {
    place(i).copyToArray(matrices, 16 * i);
    const r = rows[i % rows.length];
    settings.set([r.start, r.end, (i * 0.37 * r.rate) % (r.end - r.start + 1), r.rate], 4 * i);
  }
  for (const mesh of character.meshes) {
    mesh.bakedVertexAnimationManager = manager;
    mesh.thinInstanceSetBuffer("matrix", matrices, 16, true);
    mesh.thinInstanceSetBuffer("bakedVertexAnimationSettingsInstanced", settings, 4, true);
    mesh.thinInstanceRefreshBoundingInfo(false);
  }
  stage(scene, n, height * 0.8, height);
  const advance = (t) => {
    manager.time = t;
  };
  const texture = { bytes: vat.bytes, width: vat.width, height: vat.height };
  return { n, contender: "Babylon BakedVertexAnimationManager", scene, advance, setupStart, extra: { texture } };
}

async function main() {
  // asked first: an answer from the GL waits for whatever SwiftShader is still drawing
  const probe = document.createElement("canvas").getContext("webgl2");
  const info = probe.getExtension("WEBGL_debug_renderer_info");
  const renderer = info ? probe.getParameter(info.UNMASKED_RENDERER_WEBGL) : probe.getParameter(probe.RENDERER);
  probe.getExtension("WEBGL_lose_context")?.loseContext();
  const rows = [];
  for (const n of counts) {
    const contenders = [];
    for (const setup of [bonevatSetup, babylonSetup]) {
      const canvas = document.createElement("canvas");
      canvas.width = 640;
      canvas.height = 360;
      document.body.appendChild(canvas);
      contenders.push(await setup(canvas, n));
    }
    rows.push(...(await timeFrames(contenders)));
    for (const c of document.querySelectorAll("canvas")) c.remove();
  }
  return { rows, renderer };
}

window.__bonevat = main().catch((e) => ({ error: String(e.stack ?? e) }));
