"""Reading, sampling and encoding, each on its own, against the commit before the change.

Run from the repository root::

    python bench/bench_stages.py                              # prints the Markdown section
    python bench/bench_stages.py --write docs/benchmarks.md   # ... and replaces it there
    python bench/bench_stages.py --quick                      # a smoke run (small library, 1 round)
    python bench/bench_stages.py --against 01e4191 --against 321655e   # several commits before

Each input (the synthetic library of bench_bake.py, built once into a temporary folder, and the
sample assets) is measured in child processes that import either a baseline commit's ``src/``
(``--against``, repeatable, default the commit before the bake was sped up) or the working tree's,
alternating round by round (bench/_baseline.py). A child reads the file with ``read_gltf``, builds the
character, and then for every clip at 30 fps samples the deltas (``sample_deltas``) and runs each
mode's encoder (``ENCODERS``) on them, timing each stage with ``time.perf_counter``; pygltflib is
imported before the read is timed, and each stage's process CPU time is kept beside its wall
time. The tables give the medians over rounds and their ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from _baseline import DEFAULT_BASELINE, checkout, interleaved, medians, resolve
from _docs import write_sections
from _harness import machine_info, markdown_table

REPO = Path(__file__).resolve().parents[1]
ASSET_DIR = REPO / "tests" / "assets"
ASSETS = ("RiggedSimple.glb", "CesiumMan.glb", "Soldier.glb", "RobotExpressive.glb")
MODES = ("lbs", "matrix", "dqs")
SECTION = "## Reading, sampling and encoding against the commit before"


def worker(path: str, fps: float) -> dict:
    """One round in this process: the stages' seconds and the bone-frames they covered."""
    import pygltflib  # noqa: F401  (imported before the clock starts, in either version)

    from bonevat.encode.bones import ENCODERS
    from bonevat.io.gltf_reader import read_gltf
    from bonevat.rig import build_character
    from bonevat.sample import frame_grid, sample_deltas

    clock = time.perf_counter
    cpu = time.process_time
    t0 = clock()
    scene = read_gltf(path)
    out = {"read_s": clock() - t0}
    character = build_character(scene)
    pivots = character.skeleton.pivots
    stages = ["sample", *MODES]
    spent = dict.fromkeys([*(f"{m}_s" for m in stages), *(f"{m}_cpu_s" for m in stages)], 0.0)
    bone_frames = 0
    for clip in scene.clips:
        times = frame_grid(clip, fps).times
        t0, c0 = clock(), cpu()
        deltas = sample_deltas(character, clip, times)
        spent["sample_s"] += clock() - t0
        spent["sample_cpu_s"] += cpu() - c0
        for m in MODES:
            t0, c0 = clock(), cpu()
            ENCODERS[m](deltas, pivots)
            spent[f"{m}_s"] += clock() - t0
            spent[f"{m}_cpu_s"] += cpu() - c0
        bone_frames += deltas.shape[0] * deltas.shape[1]
    out.update(spent)
    out["bone_frames"] = bone_frames
    return out


def _rate(bone_frames: float, seconds: float) -> str:
    return f"{bone_frames / seconds / 1e6:.2f} M" if seconds > 0 else "—"


def _s(x: float) -> str:
    return f"{x:.3f}" if x < 10 else f"{x:.2f}"


def tables(results: dict[str, dict[str, list[dict]]], befores: list[str]) -> list[str]:
    """Markdown: per input the read time, and per stage the seconds of every source, the speed-up
    over each commit before by wall time and by process CPU time (which other work on a shared
    machine does not inflate), and the working tree's bone-frames per second by either."""
    short = [b.split()[-1].strip("()") for b in befores]
    head = ["input", "stage", *(f"{b} s" for b in befores), "now s"]
    head += [f"speed-up over {b}" for b in short] + [f"CPU speed-up over {b}" for b in short]
    head += ["now bone-frames/s", "now bone-frames/s (CPU)"]
    rows = []

    def cpu(x: dict, keys: list[str]) -> float:
        return sum(x.get(f"{k}_cpu_s", x[f"{k}_s"]) for k in keys)

    for name, runs in results.items():
        b = [medians(runs[label]) for label in befores]
        n = medians(runs["now"])
        bf = n["bone_frames"]
        cells = [name, "read_gltf", *(_s(x["read_s"]) for x in b), _s(n["read_s"])]
        cells += [f"{x['read_s'] / n['read_s']:.1f}×" for x in b] + [""] * (len(b) + 2)
        rows.append(cells)
        stages = [("sample_deltas", ["sample"])]
        stages += [(f"encode_{m}", [m]) for m in MODES]
        stages += [(f"sample + encode_{m}", ["sample", m]) for m in MODES]
        for label, keys in stages:
            wall = [sum(x[f"{k}_s"] for k in keys) for x in b]
            now = sum(n[f"{k}_s"] for k in keys)
            cells = ["", label, *(_s(w) for w in wall), _s(now), *(f"{w / now:.1f}×" for w in wall)]
            cells += [f"{cpu(x, keys) / cpu(n, keys):.1f}×" for x in b]
            cells += [_rate(bf, now), _rate(bf, cpu(n, keys))]
            rows.append(cells)
    right = set(range(2, len(head)))
    return [markdown_table(head, rows, right=right)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", nargs=2, metavar=("PATH", "FPS"), help=argparse.SUPPRESS)
    ap.add_argument(
        "--against",
        action="append",
        help=f"a baseline commit; repeat for several (default {DEFAULT_BASELINE})",
    )
    ap.add_argument("--rounds", type=int, default=None, help="rounds per input and source (default 3)")
    ap.add_argument("--quick", action="store_true", help="a small library, the assets, 1 round")
    ap.add_argument("--no-assets", action="store_true", help="the library only")
    ap.add_argument("--json", type=Path, help="also write every round's figures to this JSON file")
    ap.add_argument("--write", type=Path, help="replace this section in a Markdown file (docs/benchmarks.md)")
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker[0], float(args.worker[1]))))
        return 0
    rounds = args.rounds or (1 if args.quick else 3)
    from bench_bake import FULL, QUICK, LibrarySpec, library_glb

    spec = LibrarySpec(**(QUICK if args.quick else FULL))
    srcs = {f"before ({resolve(rev)[:7]})": checkout(rev) for rev in args.against or [DEFAULT_BASELINE]}
    befores = list(srcs)
    srcs["now"] = REPO / "src"
    load = [os.getloadavg()[0]]
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    script = Path(__file__).resolve()
    results: dict[str, dict[str, list[dict]]] = {}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bonevat-stages-") as tmp:
        lib = Path(tmp) / "library.glb"
        lib.write_bytes(library_glb(spec))
        inputs = [("library", lib)]
        if not args.no_assets:
            inputs += [(Path(a).stem, ASSET_DIR / a) for a in ASSETS if (ASSET_DIR / a).exists()]
        for name, path in inputs:
            log(f"{name}: {rounds} rounds × {len(srcs)} sources ...")
            results[name] = interleaved(srcs, script, [str(path), "30"], rounds)
            load.append(os.getloadavg()[0])
        lib_mib = lib.stat().st_size / 2**20
    total = time.perf_counter() - started
    bf = medians(results["library"]["now"])["bone_frames"]
    cmd = "python bench/bench_stages.py" + "".join(" " + a for a in (sys.argv[1:] if argv is None else argv))
    named = " and ".join(b.split()[-1].strip("()") for b in befores)
    lines = [
        SECTION,
        "",
        f"`{cmd}` ({total / 60:.1f} minutes). Each stage of the bake on its own, in child processes "
        f"that import the commit{'s' if len(befores) > 1 else ''} before the change ({named}) or the "
        f"working tree, alternating round by round (`bench/_baseline.py`); medians of {rounds} round"
        f"{'s' if rounds != 1 else ''}, wall time, and for the working tree also its process CPU "
        "time (what other work on a shared machine does not inflate). "
        f"The library is bench_bake.py's ({spec.bones} bones in a binary tree, {spec.clips} clips of "
        f"{spec.frames + 1} frames at 30 fps, {lib_mib:.1f} MiB .glb, {bf:,.0f} bone-frames); the "
        "assets are tests/assets/'s. `read_gltf` parses and checks the file into a Scene; "
        "`sample_deltas` poses every clip at every frame (D = G · IBM); `encode_<mode>` turns those "
        "deltas into the mode's texels. Bone-frames per second is bones × frames / seconds.",
        "",
        *machine_info(),
        f"- load average (1 min) before and after each input: {', '.join(f'{x:.1f}' for x in load)}",
        "",
        *tables(results, befores),
        "",
        "What changed by 321655e: `read_gltf` reads the JSON itself (pygltflib types only the carried "
        "materials and objects with properties the schema check does not declare) and accessors from "
        "views of their buffer; `sample_deltas` evaluates the channels that share key times together, "
        "slerp's arc once per key interval, and poses each level of the hierarchy for every frame "
        "at once in component-major arrays; the encoders take the polar factor by Newton's "
        "iteration (the SVD only for mirrored, singular or strongly sheared bones) and the "
        "quaternion in closed form, over all frames and bones at once.",
        "",
        "What changed after it: a rig whose posed nodes all have uniform positive scales, whose rest "
        "matrices are their TRS and whose inverse binds are affine with positive determinant "
        "(`bonevat.anim.rigid`) is posed as quaternions, translations and scales down the hierarchy, "
        "each level's products in a few broadcast numpy calls into reused buffers, and its deltas "
        "come as a read-only view of component-major (4, 4, B, F) storage that carries their "
        "rotations and scales to the encoders: `lbs` and `dqs` texels then need no polar "
        "decomposition and no matrix → quaternion conversion. Every other rig takes the matrix path "
        "of 321655e unchanged: the sample assets but RiggedSimple hold float32-rounded scales "
        "such as (0.99999994, 1, 0.99999994), whose shear the polar factor of the matrix path "
        "sees. The texels are those of the commits before to float64 rounding "
        "(tests/test_fast_bake.py).",
        "",
    ]
    text = "\n".join(lines)
    if args.json:
        args.json.write_text(json.dumps(results))
    print(text)
    if args.write:
        write_sections(args.write, text)
        log(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
