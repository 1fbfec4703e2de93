"""Reading, sampling and encoding, each on its own, against the commit before the change.

Run from the repository root::

    python bench/bench_stages.py                              # prints the Markdown section
    python bench/bench_stages.py --write docs/benchmarks.md   # ... and replaces it there
    python bench/bench_stages.py --quick                      # a smoke run (small library, 1 round)

Each input (the synthetic library of bench_bake.py, built once into a temporary folder, and the
sample assets) is measured in child processes that import either the baseline commit's ``src/``
(``--against``, default the commit before the bake was sped up) or the working tree's, alternating
round by round (bench/_baseline.py). A child reads the file with ``read_gltf``, builds the
character, and then for every clip at 30 fps samples the deltas (``sample_deltas``) and runs each
mode's encoder (``ENCODERS``) on them, timing each stage with ``time.perf_counter``; pygltflib is
imported before the read is timed. The tables give the medians over rounds and their ratio.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from _baseline import DEFAULT_BASELINE, interleaved, medians, sources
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

    t0 = time.perf_counter()
    scene = read_gltf(path)
    out = {"read_s": time.perf_counter() - t0}
    character = build_character(scene)
    pivots = character.skeleton.pivots
    spent = dict.fromkeys(["sample_s", *(f"{m}_s" for m in MODES)], 0.0)
    bone_frames = 0
    for clip in scene.clips:
        times = frame_grid(clip, fps).times
        t0 = time.perf_counter()
        deltas = sample_deltas(character, clip, times)
        spent["sample_s"] += time.perf_counter() - t0
        for m in MODES:
            t0 = time.perf_counter()
            ENCODERS[m](deltas, pivots)
            spent[f"{m}_s"] += time.perf_counter() - t0
        bone_frames += deltas.shape[0] * deltas.shape[1]
    out.update(spent)
    out["bone_frames"] = bone_frames
    return out


def _rate(bone_frames: float, seconds: float) -> str:
    return f"{bone_frames / seconds / 1e6:.2f} M" if seconds > 0 else "—"


def _s(x: float) -> str:
    return f"{x:.3f}" if x < 10 else f"{x:.2f}"


def tables(results: dict[str, dict[str, list[dict]]], before: str) -> list[str]:
    """Markdown: per input the read time, and per stage the seconds and bone-frames per second."""
    head = ["input", "stage", f"{before} s", "now s", "speed-up"]
    head += [f"{before} bone-frames/s", "now bone-frames/s"]
    rows = []

    def row(name: str, label: str, b: float, n: float, bf: float | None) -> list[str]:
        rates = [_rate(bf, b), _rate(bf, n)] if bf else ["", ""]
        return [name, label, _s(b), _s(n), f"{b / n:.1f}×", *rates]

    for name, runs in results.items():
        b, n = medians(runs[before]), medians(runs["now"])
        bf = n["bone_frames"]
        rows.append(row(name, "read_gltf", b["read_s"], n["read_s"], None))
        rows.append(row("", "sample_deltas", b["sample_s"], n["sample_s"], bf))
        for m in MODES:
            rows.append(row("", f"encode_{m}", b[f"{m}_s"], n[f"{m}_s"], bf))
        for m in MODES:
            bs, ns = b["sample_s"] + b[f"{m}_s"], n["sample_s"] + n[f"{m}_s"]
            rows.append(row("", f"sample + encode_{m}", bs, ns, bf))
    return [markdown_table(head, rows, right={2, 3, 4, 5, 6})]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", nargs=2, metavar=("PATH", "FPS"), help=argparse.SUPPRESS)
    ap.add_argument(
        "--against", default=DEFAULT_BASELINE, help=f"baseline commit (default {DEFAULT_BASELINE})"
    )
    ap.add_argument("--rounds", type=int, default=None, help="rounds per input and source (default 3)")
    ap.add_argument("--quick", action="store_true", help="a small library, the assets, 1 round")
    ap.add_argument("--no-assets", action="store_true", help="the library only")
    ap.add_argument("--write", type=Path, help="replace this section in a Markdown file (docs/benchmarks.md)")
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker[0], float(args.worker[1]))))
        return 0
    rounds = args.rounds or (1 if args.quick else 3)
    from bench_bake import FULL, QUICK, LibrarySpec, library_glb

    spec = LibrarySpec(**(QUICK if args.quick else FULL))
    srcs = sources(args.against)
    before = next(k for k in srcs if k != "now")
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
        lib_mib = lib.stat().st_size / 2**20
    total = time.perf_counter() - started
    bf = medians(results["library"]["now"])["bone_frames"]
    cmd = "python bench/bench_stages.py" + "".join(" " + a for a in (sys.argv[1:] if argv is None else argv))
    lines = [
        SECTION,
        "",
        f"`{cmd}` ({total / 60:.1f} minutes). Each stage of the bake on its own, in child processes "
        f"that import the commit before the change ({before}) or the working tree, alternating "
        f"round by round (`bench/_baseline.py`); medians of {rounds} round"
        f"{'s' if rounds != 1 else ''}, wall time. "
        f"The library is bench_bake.py's ({spec.bones} bones in a binary tree, {spec.clips} clips of "
        f"{spec.frames + 1} frames at 30 fps, {lib_mib:.1f} MiB .glb, {bf:,.0f} bone-frames); the "
        "assets are tests/assets/'s. `read_gltf` parses and checks the file into a Scene; "
        "`sample_deltas` poses every clip at every frame (D = G · IBM); `encode_<mode>` turns those "
        "deltas into the mode's texels. Bone-frames per second is bones × frames / seconds.",
        "",
        *machine_info(),
        "",
        *tables(results, before),
        "",
        "What changed: `read_gltf` reads the JSON itself (pygltflib types only the carried materials "
        "and objects with properties the schema check does not declare) and accessors from views "
        "of their buffer; `sample_deltas` evaluates the channels that share key times together, "
        "slerp's arc once per key interval, and poses each level of the hierarchy for every frame "
        "at once in component-major arrays; the encoders take the polar factor by Newton's "
        "iteration (the SVD only for mirrored, singular or strongly sheared bones) and the "
        "quaternion in closed form, over all frames and bones at once. The texels are those of "
        "the commit before to float64 rounding (tests/test_fast_bake.py).",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        old = args.write.read_text() if args.write.exists() else ""
        head, _, tail = old.partition(SECTION)
        rest = tail[tail.find("\n## ", 1) :] if "\n## " in tail else ""
        args.write.write_text((head.rstrip() + "\n\n" if head.strip() else "") + text + rest)
        log(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
