"""The side-by-side crowd benchmark: bone VAT (every mode, interpolation on and off), classic
vertex VAT and CPU-posed skeletal skinning, on the same scene, in one run.

    python bench/bench_crowd.py [--asset CesiumMan] [--counts 100,1000,5000] [--write docs/benchmarks.md]
    python bench/bench_crowd.py --interleave --asset Soldier --fade Idle:Run:0.3 --lods 4,2,1 [--write ...]

Each contender draws N instances of the asset's encoded mesh, each playing its own clip, start and
speed, into a 640×360 target. Per frame: CPU time (pose evaluation and upload, for skeletal, plus
command encoding and submission), frame time (until the device reports the work done), their
difference as GPU time, and bytes uploaded; memory is what the contender keeps on the GPU. Medians
over the measured frames after warm-up. Which device produced them is printed: on Mesa lavapipe the
"GPU" is the CPU, so ratios speak of shader cost, not of memory bandwidth.

``--against REV`` measures the working tree against commit REV side by side: each round runs a
``--worker`` child per version (bench/_baseline.py, the order alternating), which bakes the asset with
that version, draws the interpolated 4-influence bone-VAT crowd of each mode and the skeletal crowd at
one N, and reports their GPU times; the section quotes the medians and each version's median ratio
to skeletal skinning.

``--interleave`` draws, instead, the plain single-clip bone-VAT crowd (every instance on clip A, 4
influences), the same crowd cross-fading A → B (``--fade``, the preview's ``vs_fade`` entry) and each
influence LOD of ``--lods``, one frame of each per round, the order rotated every round, so that the
machine's noise falls on all of them alike; it reports medians and the median of each round's ratio
to the plain draw.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from _docs import write_sections
from _harness import markdown_table

from bonevat.bake import BakeOptions, bake
from bonevat.decode import evaluate
from bonevat.io.bake_reader import read_bake
from bonevat.io.gltf_reader import read_gltf
from bonevat.output import write_bake
from bonevat.render.preview import (
    VERTEX_LAYOUT,
    Target,
    crowd,
    crowd_vertex_buffers,
    fade_crowd,
    fade_vertex_buffers,
    lit_pipeline,
    look_at_crowd,
    mesh_buffers,
    preview_wgsl,
    view_uniform,
)
from bonevat.rig import build_character
from bonevat.sample import sample_deltas
from bonevat.shaders import specialize

ASSETS = Path(__file__).resolve().parents[1] / "tests" / "assets"
SECTION = "## Crowd rendering: bone VAT against vertex VAT and skeletal skinning"
SECTION_FADE = "## Crowd cross-fades: clip transitions against the single-clip draw"
SECTION_LOD = "## Influence LOD: the crowd drawn with 4, 2 and 1 influences"
WIDTH, HEIGHT = 640, 360

COMMON = """
struct View { view_proj: mat4x4<f32>, light: vec4<f32>, params: vec4<f32> }
@group(0) @binding(0) var<uniform> view: View;
struct VertexIn {
    @builtin(vertex_index) index: u32,
    @location(0) position: vec3<f32>, @location(1) normal: vec3<f32>, @location(2) color: vec4<f32>,
    @location(3) uv1: vec2<f32>, @location(4) uv2: vec2<f32>,
    @location(5) offset: vec4<f32>, @location(6) playback: vec4<f32>,
    @builtin(instance_index) instance: u32,
}
struct VertexOut { @builtin(position) clip_position: vec4<f32>, @location(0) normal: vec3<f32> }
@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    let lambert = max(dot(normalize(in.normal), normalize(view.light.xyz)), 0.0);
    return vec4<f32>(vec3<f32>(0.7) * (0.25 + 0.75 * lambert), 1.0);
}
"""

VERTEX_VAT = """
@group(0) @binding(1) var vat_pos: texture_2d<f32>;
@group(0) @binding(2) var vat_nrm: texture_2d<f32>;
@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    let fr = bv_frame(i32(v.playback.x), bv_clip_time(view.params.x, v.playback.y, v.playback.z), true);
    let a = vec2<i32>(i32(v.index), fr.row_a - 1);  // the vertex VAT has no pivot row
    let b = vec2<i32>(i32(v.index), fr.row_b - 1);
    let p = mix(textureLoad(vat_pos, a, 0), textureLoad(vat_pos, b, 0), fr.u);
    let n = mix(textureLoad(vat_nrm, a, 0), textureLoad(vat_nrm, b, 0), fr.u);
    var out: VertexOut;
    out.clip_position = view.view_proj * vec4<f32>(p.xyz + v.offset.xyz, 1.0);
    out.normal = n.xyz;
    return out;
}
"""

SKELETAL = """
@group(0) @binding(1) var<storage, read> palette: array<vec4<f32>>;  // per instance, per bone: 3 rows
@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    let bones = bv_bones_of(v.color, v.uv1, v.uv2);
    let w = vec4<f32>(v.color.rgb, 1.0 - (v.color.r + v.color.g + v.color.b));
    let base = i32(v.instance) * @BONES@ * 3;
    var r0 = vec4<f32>(0.0);
    var r1 = vec4<f32>(0.0);
    var r2 = vec4<f32>(0.0);
    for (var i = 0; i < 4; i++) {
        let k = base + bones[i] * 3;
        r0 += w[i] * palette[k];
        r1 += w[i] * palette[k + 1];
        r2 += w[i] * palette[k + 2];
    }
    let p4 = vec4<f32>(v.position, 1.0);
    let p = vec3<f32>(dot(r0, p4), dot(r1, p4), dot(r2, p4));
    let n = vec3<f32>(dot(r0.xyz, v.normal), dot(r1.xyz, v.normal), dot(r2.xyz, v.normal));
    var out: VertexOut;
    out.clip_position = view.view_proj * vec4<f32>(p + v.offset.xyz, 1.0);
    out.normal = n;
    return out;
}
"""


class Scene:
    """GPU state shared by the contenders: mesh, instances, targets."""

    def __init__(self, files, count):
        import wgpu

        from bonevat.gpu.compute import device_and_adapter

        self.adapter, self.device = device_and_adapter()
        self.files, self.meta = files, files.meta
        self.mesh = mesh_buffers(files)
        self.offsets, self.playback = crowd(self.meta, count, seed=0)
        self.count = count
        d, usage = self.device, wgpu.BufferUsage
        self.vbufs = [
            d.create_buffer_with_data(data=self.mesh[n].tobytes(), usage=usage.VERTEX)
            for n, _ in VERTEX_LAYOUT
        ]
        self.ibuf = d.create_buffer_with_data(data=self.mesh["indices"].tobytes(), usage=usage.INDEX)
        self.inst = d.create_buffer_with_data(
            data=np.concatenate([self.offsets, self.playback], axis=1).tobytes(), usage=usage.VERTEX
        )
        self.ubuf = d.create_buffer(size=96, usage=usage.UNIFORM | usage.COPY_DST | usage.COPY_SRC)
        self.target = Target(d, WIDTH, HEIGHT)
        self.view_proj = look_at_crowd(self.meta, self.offsets, WIDTH / HEIGHT)
        self.base_bytes = sum(self.mesh[n].nbytes for n in self.mesh) + self.count * 32 + 96

    def texture(self, image):
        import wgpu

        fmt = "rgba16float" if image.dtype == np.float16 else "rgba32float"
        tex = self.device.create_texture(
            size=(image.shape[1], image.shape[0], 1),
            format=fmt,
            usage=wgpu.TextureUsage.TEXTURE_BINDING | wgpu.TextureUsage.COPY_DST,
        )
        self.device.queue.write_texture(
            {"texture": tex, "mip_level": 0, "origin": (0, 0, 0)},
            image.tobytes(),
            {
                "offset": 0,
                "bytes_per_row": image.shape[1] * 8 if fmt == "rgba16float" else image.shape[1] * 16,
                "rows_per_image": image.shape[0],
            },
            (image.shape[1], image.shape[0], 1),
        )
        return tex

    def pipeline(self, code, resources, buffers=None, entry="vs_main"):
        """resources: list of (binding, layout entry, resource); buffers: the vertex buffer layouts
        (default: the crowd's, instances of 32 bytes)."""
        import wgpu

        d = self.device
        vis = wgpu.ShaderStage.VERTEX | wgpu.ShaderStage.FRAGMENT
        entries = [{"binding": 0, "visibility": vis, "buffer": {"type": "uniform"}}]
        entries += [{"binding": b, "visibility": wgpu.ShaderStage.VERTEX, **lay} for b, lay, _ in resources]
        layout = d.create_bind_group_layout(entries=entries)
        group = d.create_bind_group(
            layout=layout,
            entries=[
                {"binding": 0, "resource": {"buffer": self.ubuf, "offset": 0, "size": 96}},
                *({"binding": b, "resource": r} for b, _, r in resources),
            ],
        )
        module = d.create_shader_module(code=code)
        pipe = lit_pipeline(d, module, layout, buffers or crowd_vertex_buffers(self.mesh), entry)
        return pipe, group

    def frame(self, pipe, group, t, before=None, inst=None):
        """Draw one frame at time t (instances from ``inst``, default the crowd's); returns (cpu
        seconds, frame seconds, bytes uploaded)."""
        t0 = time.perf_counter()
        uploaded = before(t) if before else 0
        self.device.queue.write_buffer(self.ubuf, 0, view_uniform(self.view_proj, t))

        def draw(rp):
            rp.set_pipeline(pipe)
            rp.set_bind_group(0, group)
            for i, vb in enumerate(self.vbufs):
                rp.set_vertex_buffer(i, vb)
            rp.set_vertex_buffer(len(self.vbufs), inst or self.inst)
            rp.set_index_buffer(self.ibuf, "uint32")
            rp.draw_indexed(len(self.mesh["indices"]), self.count)

        self.target.submit(draw)
        t1 = time.perf_counter()
        # waits for the queue to finish (wgpu-py 0.32's on_submitted_work_done_sync fails in cffi)
        self.device.queue.read_buffer(self.ubuf, 0, 4)
        return t1 - t0, time.perf_counter() - t0, uploaded + 96


def bone_vat(scene, interpolate, influences=4, fade=False):
    code = preview_wgsl(scene.meta)
    if not interpolate:
        code = code.replace("const BV_INTERPOLATE: bool = true;", "const BV_INTERPOLATE: bool = false;")
    code = code.replace("const BV_INFLUENCES: i32 = 4;", f"const BV_INFLUENCES: i32 = {influences};")
    image = scene.files.texture.image.astype(np.float16 if scene.meta["precision"] == "half" else np.float32)
    tex = scene.texture(image)
    lay = {"texture": {"sample_type": "unfilterable-float", "view_dimension": "2d"}}
    res = [(1, lay, tex.create_view())]
    if fade:  # the preview's cross-fade entry: a third instance vec4 (clip B, start B, fade start, length)
        pipe = scene.pipeline(code, res, fade_vertex_buffers(crowd_vertex_buffers(scene.mesh)), "vs_fade")
        return pipe, None, image.nbytes
    return scene.pipeline(code, res), None, image.nbytes


def vertex_vat(scene):
    """Classic vertex VAT: every vertex's position and normal at every frame (decoded from the bake
    itself, so both VATs show the same animation), RGBA16F, one row per frame."""
    files, meta = scene.files, scene.meta
    pos, nrm = [], []
    for ci, clip in enumerate(meta["clips"]):
        for f in range(clip["frames"]):
            t = f / clip["rate"] if clip["rate"] else 0.0
            p, n = evaluate(files, ci, t, loop=False, interpolate=False, normals=True)
            pos.append(np.hstack([p, np.ones((len(p), 1), np.float32)]))
            nrm.append(np.hstack([n, np.zeros((len(n), 1), np.float32)]))
    pos = np.stack(pos).astype(np.float16)
    nrm = np.stack(nrm).astype(np.float16)
    lib = specialize("wgsl", meta).split("fn bv_fetch")[0]  # constants only: the clip table
    frame_fns = specialize("wgsl", meta)
    code = (
        COMMON
        + lib
        + "\n"
        + frame_fns[frame_fns.index("// Clip-local time") : frame_fns.index("fn bv_bones_of")]
    )
    code += VERTEX_VAT
    lay = {"texture": {"sample_type": "unfilterable-float", "view_dimension": "2d"}}
    tp, tn = scene.texture(pos), scene.texture(nrm)
    return (
        scene.pipeline(code, [(1, lay, tp.create_view()), (2, lay, tn.create_view())]),
        None,
        pos.nbytes + nrm.nbytes,
    )


def skeletal(scene, character, source_clips):
    """Engines' skinned meshes: the CPU poses every instance every frame and uploads 3×4 bone
    matrices; the GPU blends them (matrix-palette skinning)."""
    import wgpu

    meta, bones = scene.meta, character.skeleton.count
    palette = scene.device.create_buffer(
        size=scene.count * bones * 48, usage=wgpu.BufferUsage.STORAGE | wgpu.BufferUsage.COPY_DST
    )
    wgsl = specialize("wgsl", meta)
    code = (
        COMMON
        + wgsl[: wgsl.index("fn bv_fetch")]
        + wgsl[wgsl.index("fn bv_bones_of") : wgsl.index("fn bv_rotate")]
    )
    code += SKELETAL.replace("@BONES@", str(bones))
    lay = {"buffer": {"type": "read-only-storage"}}
    pipe = scene.pipeline(code, [(1, lay, {"buffer": palette, "offset": 0, "size": palette.size})])
    clips = [next(c for c in source_clips if c.name == m["name"]) for m in meta["clips"]]
    periods = np.array([max(c["loop_period"], 1e-6) for c in meta["clips"]])
    clip_of = scene.playback[:, 0].astype(int)

    def pose(t):
        local = np.mod((t - scene.playback[:, 1]) * scene.playback[:, 2], periods[clip_of])
        mats = np.empty((scene.count, bones, 3, 4), np.float32)
        for ci, clip in enumerate(clips):
            sel = np.flatnonzero(clip_of == ci)
            if len(sel):
                times = clip.start + np.minimum(local[sel], clip.duration)
                mats[sel] = sample_deltas(character, clip, times)[:, :, :3, :]
        scene.device.queue.write_buffer(palette, 0, mats.tobytes())
        return mats.nbytes

    return pipe, pose, palette.size


def measure(scene, pipe, group, before, frames, warmup=2):
    rows = []
    for k in range(warmup + frames):
        r = scene.frame(pipe, group, 0.5 + k / 30.0, before)
        if k >= warmup:
            rows.append(r)
    cpu = statistics.median(r[0] for r in rows)
    frame = statistics.median(r[1] for r in rows)
    return {
        "cpu_ms": 1e3 * cpu,
        "frame_ms": 1e3 * frame,
        "gpu_ms": 1e3 * max(frame - cpu, 0.0),
        "upload": int(statistics.median(r[2] for r in rows)),
    }


def influences(k):
    return f"{k} influence{'s' if k > 1 else ''}"


def interleaved(files, count, fade, lods, rounds, warmup=2, start=0.5):
    """The plain bone-VAT crowd (4 influences), each other influence count of ``lods`` and, with
    ``fade`` = (clip A, clip B, length), the crowd cross-fading A → B from scene time ``start``: one
    frame of each per round, the order rotated every round; the measured rounds are spread over the
    fade, every instance mid-transition. With a fade, every draw plays clip A. → list of rows as
    measure()'s, plus ``ratio``: each round's GPU time over the plain draw's, median, min and max."""
    import wgpu

    scene = Scene(files, count)
    length = fade[2] if fade else 0.3
    fade_inst = None
    if fade:
        playback, fades = fade_crowd(scene.meta, scene.playback, (fade[0], fade[1], start, length))

        def buffer(*columns):
            data = np.concatenate(columns, axis=1).astype(np.float32).tobytes()
            return scene.device.create_buffer_with_data(data=data, usage=wgpu.BufferUsage.VERTEX)

        scene.inst, fade_inst = buffer(scene.offsets, playback), buffer(scene.offsets, playback, fades)
    contenders = {}  # name -> (pipeline, bind group, instance buffer, GPU memory)
    for k in [4] + [k for k in lods if k != 4]:
        (pipe, group), _, mem = bone_vat(scene, True, k)
        contenders[influences(k)] = (pipe, group, None, mem + scene.base_bytes)
    if fade:
        (pipe, group), _, mem = bone_vat(scene, True, 4, fade=True)
        mem += scene.base_bytes + count * 16  # the fade vec4 of every instance
        contenders[f"cross-fade {fade[0]} → {fade[1]}"] = (pipe, group, fade_inst, mem)
    names, samples = list(contenders), {name: [] for name in contenders}
    for k in range(warmup + rounds):
        t = start + length * (k - warmup + 0.5) / rounds if k >= warmup else start
        for name in names[k % len(names) :] + names[: k % len(names)]:
            pipe, group, inst, _ = contenders[name]
            r = scene.frame(pipe, group, t, inst=inst)
            if k >= warmup:
                samples[name].append((r[0], r[1], r[1] - r[0]))
    plain = [g for _, _, g in samples[names[0]]]
    rows = []
    for name in names:
        cpu, frame, gpu = (list(x) for x in zip(*samples[name], strict=True))
        ratio = [g / p for g, p in zip(gpu, plain, strict=True)]
        rows.append(
            {
                "N": count,
                "mode": scene.meta["mode"],
                "contender": name,
                "cpu_ms": 1e3 * statistics.median(cpu),
                "frame_ms": 1e3 * statistics.median(frame),
                "gpu_ms": 1e3 * statistics.median(gpu),
                "ratio": (statistics.median(ratio), min(ratio), max(ratio)),
                "instance": 48 if contenders[name][2] else 32,
                "memory": contenders[name][3],
            }
        )
        print(rows[-1], flush=True)
    return rows


SECTION_AGAINST = "## The leaner shader: crowd GPU time against skeletal skinning, before and after"


def worker(args) -> None:
    """One measurement for ``--against``: at N = the one count, each mode's interpolated bone-VAT
    crowd (4 influences) and the skeletal crowd; one JSON line of GPU and frame times."""
    import json

    n = int(args.counts)
    src = ASSETS / f"{args.asset}.glb"
    character = build_character(read_gltf(src))
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for m in args.modes.split(","):
            files = read_bake(write_bake(bake(src, BakeOptions(mode=m)), Path(tmp) / m))
            scene = Scene(files, n)
            (pipe, group), before, _ = bone_vat(scene, True, 4)
            r = measure(scene, pipe, group, before, args.frames)
            out[f"{m}_gpu_ms"], out[f"{m}_frame_ms"] = r["gpu_ms"], r["frame_ms"]
        (pipe, group), before, _ = skeletal(scene, character, character.scene.clips)
        r = measure(scene, pipe, group, before, args.frames)
        out["skeletal_gpu_ms"], out["skeletal_frame_ms"] = r["gpu_ms"], r["frame_ms"]
    for m in args.modes.split(","):
        out[f"{m}_ratio"] = out[f"{m}_gpu_ms"] / out["skeletal_gpu_ms"]
    print(json.dumps(out))


def against(args) -> None:
    """``--against REV``: the working tree and REV interleaved, round by round (bench/_baseline.py)."""
    import statistics

    from _baseline import interleaved as alternate
    from _baseline import medians, sources

    from bonevat.gpu.compute import gpu_available

    srcs = sources(args.against)
    wargs = [
        "--asset",
        args.asset,
        "--counts",
        args.counts,
        "--modes",
        args.modes,
        "--frames",
        str(args.frames),
    ]
    runs = alternate(srcs, Path(__file__).resolve(), wargs, args.rounds)
    modes = args.modes.split(",")
    med = {label: medians(r) for label, r in runs.items()}
    (before, now) = list(srcs)
    rows = []
    for m in modes:
        ratios = {lab: [r[f"{m}_ratio"] for r in runs[lab]] for lab in srcs}
        rows.append(
            [
                f"bone VAT {m}, interpolated",
                *(f"{med[lab][f'{m}_gpu_ms']:.1f}" for lab in (before, now)),
                *(
                    f"{statistics.median(ratios[lab]):.2f} ({min(ratios[lab]):.2f}–{max(ratios[lab]):.2f})"
                    for lab in (before, now)
                ),
                f"{med[now][f'{m}_gpu_ms'] / med[before][f'{m}_gpu_ms']:.2f}",
            ]
        )
    rows.append(
        [
            "skeletal (CPU pose + upload)",
            *(f"{med[lab]['skeletal_gpu_ms']:.1f}" for lab in (before, now)),
            "1",
            "1",
            f"{med[now]['skeletal_gpu_ms'] / med[before]['skeletal_gpu_ms']:.2f}",
        ]
    )
    head = [
        "contender",
        f"GPU ms/frame, {before}",
        "GPU ms/frame, now",
        f"× skeletal GPU time, {before}",
        "× skeletal GPU time, now",
        "now / before",
    ]
    cmd = (
        f"python bench/bench_crowd.py --against {args.against} --asset {args.asset} --counts {args.counts} "
        f"--modes {args.modes} --rounds {args.rounds} --frames {args.frames} --write docs/benchmarks.md"
    )
    text = "\n".join(
        [
            SECTION_AGAINST,
            "",
            f"`{cmd}` on **{gpu_available()[1]}**, {WIDTH}×{HEIGHT}, N = {args.counts} instances. Each of "
            f"{args.rounds} rounds runs one child process per version ({before}: the commit before the "
            "leaner shader; now: the working tree), the order alternating, each baking the asset with its "
            f"own version and drawing every contender for {args.frames} frames after 2 of warm-up "
            "(medians). GPU time = frame time − CPU time. The × skeletal columns are the medians of "
            "each round's ratio (range over the rounds); GPU ms are medians over the rounds.",
            "",
            markdown_table(head, rows),
            "",
        ]
    )
    print(text)
    if args.write:
        write_sections(args.write, text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--asset", default="CesiumMan")
    ap.add_argument("--counts", default="100,1000,5000")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--write", type=Path)
    ap.add_argument(
        "--lods", default="4", help="influence counts (BV_INFLUENCES) to draw bone VAT with, e.g. 4,2,1"
    )
    ap.add_argument("--modes", default="lbs,matrix,dqs")
    ap.add_argument(
        "--interleave",
        action="store_true",
        help="instead of the full table: the plain crowd, --fade and --lods side by side, frame by frame",
    )
    ap.add_argument("--fade", metavar="A:B:LENGTH", help="with --interleave: cross-fade clip A into B")
    ap.add_argument("--rounds", type=int, default=9, help="with --interleave or --against: measured rounds")
    ap.add_argument("--against", metavar="REV", help="the working tree against commit REV (one N, see above)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args)
    if args.against:
        return against(args)
    src = ASSETS / f"{args.asset}.glb"
    character = build_character(read_gltf(src))
    source_clips = character.scene.clips
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        bakes = {
            m: read_bake(write_bake(bake(src, BakeOptions(mode=m)), Path(tmp) / m))
            for m in args.modes.split(",")
        }
        if args.interleave:
            fade = args.fade.split(":") if args.fade else None
            fade = fade and (fade[0], fade[1], float(fade[2]))
            lods = [int(k) for k in args.lods.split(",")]
            rows = [
                r
                for n in (int(x) for x in args.counts.split(","))
                for files in bakes.values()
                for r in interleaved(files, n, fade, lods, args.rounds)
            ]
            return report_interleaved(args, rows)
        for n in (int(x) for x in args.counts.split(",")):
            for mode, files in bakes.items():
                lods = [int(k) for k in args.lods.split(",")]
                for interp, k in [(i, k) for i in (True, False) for k in lods]:
                    scene = Scene(files, n)
                    (pipe, group), before, mem = bone_vat(scene, interp, k)
                    r = measure(scene, pipe, group, before, args.frames)
                    results.append(
                        {
                            "N": n,
                            "contender": f"bone VAT {mode}"
                            + ("" if interp else ", no interpolation")
                            + ("" if k == 4 else f", {k} influence{'s' if k > 1 else ''}"),
                            "memory": mem + scene.base_bytes,
                            **r,
                        }
                    )
                    print(results[-1], flush=True)
            scene = Scene(next(iter(bakes.values())), n)
            (pipe, group), before, mem = vertex_vat(scene)
            results.append(
                {
                    "N": n,
                    "contender": "vertex VAT",
                    "memory": mem + scene.base_bytes,
                    **measure(scene, pipe, group, before, args.frames),
                }
            )
            print(results[-1], flush=True)
            (pipe, group), before, mem = skeletal(scene, character, source_clips)
            results.append(
                {
                    "N": n,
                    "contender": "skeletal (CPU pose + upload)",
                    "memory": mem + scene.base_bytes,
                    **measure(scene, pipe, group, before, args.frames),
                }
            )
            print(results[-1], flush=True)
    from bonevat.gpu.compute import gpu_available

    device = gpu_available()[1]
    lines = [
        SECTION,
        "",
        f"`python bench/bench_crowd.py --asset {args.asset} --counts {args.counts} --write "
        f"docs/benchmarks.md` on **{device}**, {WIDTH}×{HEIGHT}, medians of {args.frames} frames after 2 of "
        "warm-up. On lavapipe the GPU is the CPU: GPU and frame times measure shader and rasteriser cost on "
        "CPU cores, not a GPU's bandwidth; rerun the same command on a machine with a GPU for those.",
        "",
        "| N | contender | CPU ms/frame | GPU ms/frame | frame ms | × skeletal frame | uploaded B/frame "
        "| GPU memory B |",
        "|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for n in sorted({r["N"] for r in results}):
        group = [r for r in results if r["N"] == n]
        skel = next(r for r in group if r["contender"].startswith("skeletal"))
        for r in group:
            lines.append(
                f"| {n} | {r['contender']} | {r['cpu_ms']:.2f} | {r['gpu_ms']:.1f} | {r['frame_ms']:.1f} | "
                f"{r['frame_ms'] / skel['frame_ms']:.2f} | {r['upload']:,} | {r['memory']:,} |"
            )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        write_sections(args.write, text)


def report_interleaved(args, rows):
    from bonevat.gpu.compute import gpu_available

    command = (
        f"python bench/bench_crowd.py --interleave --asset {args.asset} --counts {args.counts} --modes "
        f"{args.modes}" + (f" --fade {args.fade}" if args.fade else "") + f" --lods {args.lods} --rounds "
        f"{args.rounds} --write docs/benchmarks.md"
    )
    about = (
        f"`{command}` on **{gpu_available()[1]}**, {WIDTH}×{HEIGHT}, {args.asset}: {args.rounds} rounds "
        "after 2 of warm-up, each round one frame of every contender of an (N, mode), the order rotated "
        "every round; medians of the rounds, and the median (min–max) of each round's GPU time over the "
        "plain draw's of the same round. On lavapipe the GPU is the CPU: these are a CPU rasteriser's "
        "figures, on a shared 2-core machine; rerun the same command on a machine with a GPU."
    )
    head = ["N", "mode", "contender", "CPU ms", "GPU ms", "frame ms", "× plain GPU (min–max)"]
    head += ["instance B", "GPU memory B"]

    def table(keep, plain="4 influences"):
        return markdown_table(
            head,
            [
                [
                    str(r["N"]),
                    r["mode"],
                    plain if r["contender"] == influences(4) else r["contender"],
                    f"{r['cpu_ms']:.2f}",
                    f"{r['gpu_ms']:.1f}",
                    f"{r['frame_ms']:.1f}",
                    "{:.2f} ({:.2f}–{:.2f})".format(*r["ratio"]),
                    str(r["instance"]),
                    f"{r['memory']:,}",
                ]
                for r in rows
                if keep(r)
            ],
            right=set(range(3, len(head))),
        )

    sections = []
    if args.fade:
        a, b, length = args.fade.split(":")
        sections.append(
            (
                SECTION_FADE,
                f"Every instance plays {a} and cross-fades into {b} over {length} s (the preview's `vs_fade` "
                "entry, `bv_skin_blend`: both clips' frames fetched and blended per influence), against the "
                f"plain single-clip draw of the same instances on {a} (`vs_main`, `bv_skin`). The measured "
                "frames lie inside the fade. " + about,
                table(
                    lambda r: r["contender"] == influences(4) or r["contender"].startswith("cross-fade"),
                    f"single clip {a}",
                ),
            )
        )
    sections.append(
        (
            SECTION_LOD,
            "The plain crowd drawn with `BV_INFLUENCES` 4, 2 and 1 (the strongest influences, renormalised)"
            + (f", every instance on {args.fade.split(':')[0]}. " if args.fade else ". ")
            + about,
            table(lambda r: not r["contender"].startswith("cross-fade")),
        )
    )
    for title, prose, tab in sections:
        text = f"{title}\n\n{prose}\n\n{tab}\n"
        print(text)
        if args.write:
            write_sections(args.write, text)


if __name__ == "__main__":
    main()
