"""Crowd GPU time with a tenth of the instances mid-fade: the joint-space fade (the pose pass for
the fading instances, then bv_skin_pose) against the mesh-space fade (bv_skin_blend) and against no
fade (every instance on bv_skin), side by side, one frame of each per round, the order rotated.

    python bench/bench_jointfade.py [--asset Soldier] [--mode lbs] [--counts 200] [--rounds 7]
        [--write docs/benchmarks.md]

Every contender draws the same N instances: the non-fading nine tenths with the preview's vs_main
(bv_skin); the fading tenth (every tenth instance, mid-transition from clip A to B) with vs_fade
(mesh) or, after a compute dispatch of bv_pose_pass over their bones, vs_pose (joint); "no fade"
draws the tenth with vs_main too. GPU time is frame time minus CPU time (command encoding and
submission), as bench/bench_crowd.py measures it; on lavapipe the GPU is the CPU.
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
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake
from bonevat.render.preview import (
    VERTEX_LAYOUT,
    PosePass,
    Target,
    crowd,
    crowd_vertex_buffers,
    fade_crowd,
    fade_slots,
    fade_vertex_buffers,
    lit_pipeline,
    look_at_crowd,
    mesh_buffers,
    preview_wgsl,
    view_uniform,
)

ASSETS = Path(__file__).resolve().parents[1] / "tests" / "assets"
SECTION = "## Joint-space cross-fades: a tenth of the crowd mid-fade, joint against mesh space and no fade"
WIDTH, HEIGHT = 640, 360


def run(files, count: int, clips: tuple[str, str], rounds: int, warmup: int = 2) -> list[dict]:
    import wgpu

    from bonevat.gpu.compute import device_and_adapter

    _, d = device_and_adapter()
    meta = files.meta
    usage = wgpu.BufferUsage
    mesh = mesh_buffers(files)
    offsets, playback = crowd(meta, count, seed=0)
    start, length = 0.5, 1.0
    playback, fades = fade_crowd(meta, playback, (clips[0], clips[1], start, length))
    fading = np.arange(count) % 10 == 0
    vbufs = [d.create_buffer_with_data(data=mesh[n].tobytes(), usage=usage.VERTEX) for n, _ in VERTEX_LAYOUT]
    ibuf = d.create_buffer_with_data(data=mesh["indices"].tobytes(), usage=usage.INDEX)

    def buffer(*cols):
        return d.create_buffer_with_data(
            data=np.concatenate(cols, axis=1).astype(np.float32).tobytes(), usage=usage.VERTEX
        )

    rest = buffer(offsets[~fading], playback[~fading])
    few_plain = buffer(offsets[fading], playback[fading])
    few_fade = buffer(offsets[fading], playback[fading], fades[fading])
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    tex = d.create_texture(
        size=(image.shape[1], image.shape[0], 1),
        format="rgba16float" if image.dtype == np.float16 else "rgba32float",
        usage=wgpu.TextureUsage.TEXTURE_BINDING | wgpu.TextureUsage.COPY_DST,
    )
    d.queue.write_texture(
        {"texture": tex, "mip_level": 0, "origin": (0, 0, 0)},
        image.tobytes(),
        {"offset": 0, "bytes_per_row": image.shape[1] * 4 * image.itemsize, "rows_per_image": image.shape[0]},
        (image.shape[1], image.shape[0], 1),
    )
    ubuf = d.create_buffer(size=96, usage=usage.UNIFORM | usage.COPY_DST | usage.COPY_SRC)
    vis = wgpu.ShaderStage.VERTEX | wgpu.ShaderStage.FRAGMENT
    layout = d.create_bind_group_layout(
        entries=[
            {"binding": 0, "visibility": vis, "buffer": {"type": "uniform"}},
            {
                "binding": 1,
                "visibility": wgpu.ShaderStage.VERTEX,
                "texture": {"sample_type": "unfilterable-float"},
            },
        ]
    )
    group = d.create_bind_group(
        layout=layout,
        entries=[
            {"binding": 0, "resource": {"buffer": ubuf, "offset": 0, "size": 96}},
            {"binding": 1, "resource": tex.create_view()},
        ],
    )
    module = d.create_shader_module(code=preview_wgsl(meta))
    plain = lit_pipeline(d, module, layout, crowd_vertex_buffers(mesh), "vs_main")
    fade_buffers = fade_vertex_buffers(crowd_vertex_buffers(mesh))
    mesh_fade = lit_pipeline(d, module, layout, fade_buffers, "vs_fade")
    pose = PosePass(d, meta, files.texture.layout.texels_per_bone, tex, ubuf, fade_buffers, int(fading.sum()))
    target = Target(d, WIDTH, HEIGHT)
    view_proj = look_at_crowd(meta, offsets, WIDTH / HEIGHT)
    n_few, n_rest = int(fading.sum()), int((~fading).sum())

    def frame(name, t):
        t0 = time.perf_counter()
        d.queue.write_buffer(ubuf, 0, view_uniform(view_proj, t))
        few_pipe, few_group, few_inst = plain, group, few_plain
        if name == "mesh-space fade":
            few_pipe, few_inst = mesh_fade, few_fade
        elif name == "joint-space fade":
            assert pose.run(playback[fading], fades[fading], t)
            few_pipe, few_group, few_inst = pose.pipeline, pose.group, few_fade

        def draw(rp):
            for pipe, grp, inst, n in ((plain, group, rest, n_rest), (few_pipe, few_group, few_inst, n_few)):
                rp.set_pipeline(pipe)
                rp.set_bind_group(0, grp)
                for i, vb in enumerate(vbufs):
                    rp.set_vertex_buffer(i, vb)
                rp.set_vertex_buffer(len(vbufs), inst)
                rp.set_index_buffer(ibuf, "uint32")
                rp.draw_indexed(len(mesh["indices"]), n)

        target.submit(draw)
        t1 = time.perf_counter()
        d.queue.read_buffer(ubuf, 0, 4)  # waits for the queue
        return t1 - t0, time.perf_counter() - t0

    names = ["no fade", "mesh-space fade", "joint-space fade"]
    samples = {n: [] for n in names}
    for k in range(warmup + rounds):
        t = start + length * (max(k - warmup, 0) + 0.5) / rounds
        assert fade_slots(playback[fading], fades[fading], t)[1].all()
        for name in names[k % 3 :] + names[: k % 3]:
            cpu, total = frame(name, t)
            if k >= warmup:
                samples[name].append((cpu, total))
    base = [tot - cpu for cpu, tot in samples["no fade"]]
    rows = []
    for name in names:
        cpu = [c for c, _ in samples[name]]
        gpu = [tot - c for c, tot in samples[name]]
        ratio = [g / b for g, b in zip(gpu, base, strict=True)]
        rows.append(
            {
                "N": count,
                "fading": n_few,
                "contender": name,
                "cpu_ms": 1e3 * statistics.median(cpu),
                "gpu_ms": 1e3 * statistics.median(gpu),
                "ratio": (statistics.median(ratio), min(ratio), max(ratio)),
            }
        )
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--asset", default="Soldier")
    ap.add_argument("--clips", default="Idle:Run")
    ap.add_argument("--mode", default="lbs")
    ap.add_argument("--counts", default="200")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--write", type=Path)
    args = ap.parse_args()
    from bonevat.gpu.compute import gpu_available

    with tempfile.TemporaryDirectory() as tmp:
        files = read_bake(
            write_bake(bake(ASSETS / f"{args.asset}.glb", BakeOptions(mode=args.mode)), Path(tmp) / "b")
        )
        clips = tuple(args.clips.split(":"))
        rows = [r for n in args.counts.split(",") for r in run(files, int(n), clips, args.rounds)]
    command = (
        f"python bench/bench_jointfade.py --asset {args.asset} --clips {args.clips} --mode {args.mode} "
        f"--counts {args.counts} --rounds {args.rounds} --write docs/benchmarks.md"
    )
    table = markdown_table(
        ["N", "mid-fade", "contender", "CPU ms", "GPU ms", "× no fade GPU (min–max)"],
        [
            [
                str(r["N"]),
                str(r["fading"]),
                r["contender"],
                f"{r['cpu_ms']:.2f}",
                f"{r['gpu_ms']:.1f}",
                "{:.2f} ({:.2f}–{:.2f})".format(*r["ratio"]),
            ]
            for r in rows
        ],
        right={0, 1, 3, 4, 5},
    )
    text = (
        f"{SECTION}\n\n`{command}` on **{gpu_available()[1]}**, {WIDTH}×{HEIGHT}, {args.asset} {args.mode}, "
        f"{args.clips.replace(':', ' → ')}: every tenth instance mid-fade; {args.rounds} rounds after 2 of "
        "warm-up, one frame of each contender per round, the order rotated; medians, and the median "
        "(min–max) of each round's GPU time over the no-fade draw's. The joint-space frame includes the "
        "pose pass (one compute dispatch over the fading instances' bones) and its fade-parameter upload. "
        "On lavapipe the GPU is the CPU: these are a CPU rasteriser's figures on a shared 2-core machine; "
        "rerun the same command on a machine with a GPU.\n\n" + table + "\n"
    )
    print(text)
    if args.write:
        write_sections(args.write, text)


if __name__ == "__main__":
    main()
