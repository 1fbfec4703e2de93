"""Peak resident memory of ``bonevat bake`` and ``bonevat verify`` against clip length.

Run from the repository root::

    python bench/bench_memory.py --write docs/memory-scaling.md     # the reference run
    python bench/bench_memory.py --quick                            # a smoke run in a minute

One synthetic character (bench_bake's library builder: a binary tree of joints, one skinned mesh
with 4 influences per vertex and normals, one clip keyed every frame), baked and verified at 1×,
4× and 16× a clip length, each command in a fresh process whose peak resident set the kernel
reports (``os.wait4``). The default sizes are those of the Khronos BrainStem sample (18 joints,
34,159 vertices); its 35 s clip is the 16× length. ``--compare-src`` runs the same commands with
another bonevat source tree on ``PYTHONPATH`` (an older checkout's ``src``) side by side.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from _harness import machine_info, markdown_table, run_measured, source_state
from bench_bake import LibrarySpec, library_glb

FULL = {"vertices": 34159, "bones": 18, "longest": 1046}
QUICK = {"vertices": 4000, "bones": 18, "longest": 160}
FPS = 30.0
CLI = "import sys; from bonevat.cli import main; sys.exit(main(sys.argv[1:]))"


@dataclass
class Row:
    label: str
    scale: float
    frames: int
    vertices: int
    bake_s: float
    bake_mib: float
    verify_s: float
    verify_mib: float
    bake_cpu: float
    verify_cpu: float


def _bonevat(args: list[str], python_path: str | None) -> tuple[float, float, float]:
    env = dict(os.environ)
    if python_path:
        env["PYTHONPATH"] = python_path + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, "-c", CLI, *args]
    code, wall, mib, cpu = run_measured(cmd, env=env, stdout=subprocess.DEVNULL)
    if code not in (0, 1):  # verify exits 1 when over its tolerance, which is still a measurement
        raise RuntimeError(f"bonevat {' '.join(args)} exited with status {code}")
    return wall, mib, cpu


def measure(
    spec: LibrarySpec, scale: float, label: str, tmp: Path, python_path: str | None, log
) -> tuple[Row, int]:
    src = tmp / f"character-{spec.frames}.glb"
    if not src.exists():
        src.write_bytes(library_glb(spec))
    out = tmp / f"bake-{label}-{spec.frames}"
    log(f"{label} {scale:g}×: bake {spec.frames + 1} frames ...")
    bake_s, bake_mib, bake_cpu = _bonevat(["bake", str(src), "-o", str(out), "--fps", "30"], python_path)
    log(f"  {bake_s:.1f} s ({bake_cpu:.1f} s CPU), {bake_mib:,.0f} MiB; verify ...")
    verify_s, verify_mib, verify_cpu = _bonevat(["verify", str(out), "--json"], python_path)
    log(f"  {verify_s:.1f} s ({verify_cpu:.1f} s CPU), {verify_mib:,.0f} MiB")
    v = spec.vertices - spec.vertices % 3  # what library_glb builds
    row = Row(label, scale, spec.frames + 1, v, bake_s, bake_mib, verify_s, verify_mib, bake_cpu, verify_cpu)
    return row, src.stat().st_size


def _growth(rows: list[Row], attr: str) -> str:
    """MiB of peak resident memory per 1,000 more frames, between the shortest and longest clip."""
    a, b = rows[0], rows[-1]
    if b.frames == a.frames:
        return "–"
    return f"{(getattr(b, attr) - getattr(a, attr)) / (b.frames - a.frames) * 1000:,.1f}"


def table(rows: list[Row]) -> str:
    head = [
        "source",
        "clip length",
        "frames",
        "vertex-frames",
        "bake s",
        "bake CPU s",
        "bake peak MiB",
        "verify s",
        "verify CPU s",
        "verify peak MiB",
    ]
    body = [
        [
            r.label,
            f"{r.scale:g}× ({(r.frames - 1) / FPS:.1f} s)",
            f"{r.frames:,}",
            f"{r.vertices * r.frames / 1e6:,.1f} M",
            f"{r.bake_s:.1f}",
            f"{r.bake_cpu:.1f}",
            f"{r.bake_mib:,.0f}",
            f"{r.verify_s:.1f}",
            f"{r.verify_cpu:.1f}",
            f"{r.verify_mib:,.0f}",
        ]
        for r in rows
    ]
    return markdown_table(head, body, right=set(range(2, len(head))))


def document(args, command: str, rows: list[Row], glb_mib: float, total_s: float, source: list[str]) -> str:
    ours = [r for r in rows if r.label == "this tree"]
    other = [r for r in rows if r.label != "this tree"]
    v = ours[0].vertices
    vf_mib = v * 8 * 1000 / 2**20  # one float64 per vertex per frame, per 1,000 frames
    parts = [
        "# Memory against clip length",
        "",
        "Peak resident memory (the kernel's `ru_maxrss` of each command, run alone in a fresh "
        "process), wall time and CPU time (user + system of every thread, which a shared machine's "
        "load moves far less than the wall time) of `bonevat bake CHARACTER -o OUT` and "
        "`bonevat verify OUT --json` "
        "(frames and midpoints) on one synthetic character at several clip lengths.",
        "",
        f"The character is built in code by `library_glb` in `bench/bench_bake.py`: {args.bones} "
        f"joints in a binary tree, one skinned mesh of {v:,} vertices with 4 influences each, "
        "UNORM8 weights and normals, one clip with a LINEAR rotation key on every joint (and a root "
        "translation) every 1/30 s, baked at 30 fps with default options (mode `lbs`, precision "
        f"`auto`, so bake measures float16 and float32). The sizes are the Khronos BrainStem "
        f"sample's (18 joints, 34,159 vertices, one 35 s clip of 1,047 frames): at "
        f"{max(args.scales):g}× the clip is BrainStem's length.",
        "",
        "Measured on:",
        "",
        *machine_info(),
        *source,
        "",
    ]
    if args.quick:
        parts += ["**This is a `--quick` smoke run with a reduced character, not the reference run.**", ""]
    parts += [
        table(rows),
        "",
        "Growth of the peak between the shortest and the longest clip, MiB per 1,000 more frames: "
        f"bake {_growth(ours, 'bake_mib')}, verify {_growth(ours, 'verify_mib')}. Holding one "
        f"float64 per vertex per frame would cost {vf_mib:,.0f} MiB per 1,000 frames for this mesh.",
        "",
    ]
    if other:
        parts += [
            f"The `{other[0].label}` rows ran the same commands with `--compare-src` "
            f"(`{args.compare_src}` first on `PYTHONPATH`) on the clip lengths up to "
            f"{args.compare_max_scale:g}×: verify peak {_growth(other, 'verify_mib')} MiB and bake "
            f"{_growth(other, 'bake_mib')} MiB per 1,000 more frames there.",
            "",
        ]
    parts += [
        "## How to read it",
        "",
        "Bake and verify measure every vertex at every frame (verify also at every midpoint between "
        "frames), a chunk of frames at a time, and every reported figure is reduced as the chunks go "
        "(`bonevat.streaming.SampleStats`: running maxima, sums, and for the exact 99th percentile "
        "the largest 1% of the samples). The bake's accuracy pass (`bonevat.accuracy.clip_errors`, "
        "for lbs and matrix) multiplies blocks of vertices' weight rows with per-bone-frame matrix "
        "differences, at most `VERTEX_FRAME_BUDGET` vertices of a block × frames at once; verify "
        "measures chunks of `bonevat.verify.VERIFY_BUDGET` vertices × times, and for lbs and matrix "
        "(`bonevat.verify_kernel`, chunks of `CHAIN_BUDGET_SCALE` times that, `CHAIN_GROUP_CHUNKS` "
        "of them per call) one compiled kernel takes every state of the chain and its distances a "
        "vertex at a time: what a call holds is its (T, V) figures (errors, normal and velocity "
        "errors), a few arrays of vertices × times; "
        "dqs and vertex bakes skin whole meshes per chunk (about a dozen float64 "
        "(T, V, 3) arrays at once: ~200–250 MiB). What stays grows with the vertices (per-vertex "
        "worst errors, the mesh, the cached weight rows) plus bones × frames (the sampled deltas, "
        "the texels, the texture); the only vertices × frames term is that 1% store, 8 bytes per "
        "kept sample, for the error and the normal error of the times being measured. The peak is "
        "then a constant (Python, numpy, the source file and the chunk's temporaries) plus "
        "a slope in the frames, which the growth line above measures.",
        "",
        "`--mode vertex` is the exception by design: its texture holds every vertex at every frame, "
        "so its bake and verify grow with vertices × frames like the texture itself.",
        "",
        "## Regenerate",
        "",
        "```sh",
        command,
        "```",
        "",
        f"This run took {total_s / 60:.1f} minutes, building the sources included (the longest "
        f"source .glb: {glb_mib:.1f} MiB). `--vertices`, `--bones`, `--longest` (frame intervals of "
        "the longest clip) and `--scales` set the sizes; `--quick` is a smoke run "
        f"({', '.join(f'{k} {v}' for k, v in QUICK.items())}).",
        "",
    ]
    return "\n".join(parts)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--vertices", type=int, default=None, help=f"mesh vertices (default {FULL['vertices']})")
    p.add_argument("--bones", type=int, default=None, help=f"joints (default {FULL['bones']})")
    p.add_argument(
        "--longest",
        type=int,
        default=None,
        help=f"frame intervals of the longest clip at 30 fps (default {FULL['longest']})",
    )
    p.add_argument(
        "--scales", default="1,4,16", help="clip lengths relative to the shortest (default 1,4,16)"
    )
    p.add_argument("--compare-src", default=None, help="another bonevat src folder to run side by side")
    p.add_argument(
        "--compare-max-scale", type=float, default=4, help="longest scale run with --compare-src (default 4)"
    )
    p.add_argument("--quick", action="store_true", help="smoke run with a reduced character")
    p.add_argument("--write", type=Path, default=None, help="write the Markdown document here")
    args = p.parse_args(argv)
    for k, v in (QUICK if args.quick else FULL).items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    args.scales = sorted(float(s) for s in args.scales.split(","))
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    source_line, digest = source_state()
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    rows: list[Row] = []
    glb_bytes = 0
    longest = max(args.scales)
    with tempfile.TemporaryDirectory(prefix="bonevat-memory-") as tmp:
        for scale in args.scales:
            frames = max(1, round(args.longest * scale / longest))
            spec = LibrarySpec(args.bones, 1, frames, args.vertices, FPS, 1.0 / FPS, normals=True)
            row, size = measure(spec, scale, "this tree", Path(tmp), None, log)
            rows.append(row)
            glb_bytes = max(glb_bytes, size)
            if args.compare_src and scale <= args.compare_max_scale:
                rows.append(measure(spec, scale, "compared", Path(tmp), args.compare_src, log)[0])
    rows.sort(key=lambda r: (r.label != "this tree", r.scale))
    total_s = time.perf_counter() - start
    source = [f"- source: {source_line}"]
    if source_state()[1] != digest:
        source.append(
            "- note: files under src/ changed while this ran; the figures are for the modules each "
            "command imported when it started"
        )
    command = "python bench/bench_memory.py" + "".join(
        " " + shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)
    )
    print(table(rows))
    if args.write:
        text = document(args, command, rows, glb_bytes / 2**20, total_s, source)
        args.write.parent.mkdir(parents=True, exist_ok=True)
        args.write.write_text(text, encoding="utf-8")
        log(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
