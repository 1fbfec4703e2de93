"""Throughput of the numpy decoder and of the float64 reference, in vertex-influence evaluations/s;
and, against the commit before a change, the decoder, the bake's accuracy pass and verify.

    python bench/bench_verify.py [--vertices 20000] [--frames 64] [--repeat 5] [--layout both]
    python bench/bench_verify.py --against 01e4191 --write docs/benchmarks.md   # before / after

All skin the same random vertices (4 influences each) over the same frames of a 64-bone rig, side
by side in one run; medians of the repeats. Decoder: float32 texels, the shaders' arithmetic, as the
specification's skin_lbs / skin_matrix / skin_dqs compute it, as their fast gathers (the same numbers
bit for bit) do, and as SKINNERS (what evaluate, verify and the bake's accuracy pass call: the compiled
skinners, equal to the specification within a derived float rounding bound) does. Reference: float64
4×4 matrices blended per vertex (what verify compares to).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from _docs import write_sections

from bonevat.anim.transforms import compose_trs
from bonevat.decode import FAST_SKINNERS, SKINNERS, SPEC_SKINNERS, skin_matrices

try:  # the linear skinners, where the version measured names them apart
    from bonevat.decode import LINEAR_SKINNERS
except ImportError:  # pragma: no cover - an older bonevat
    LINEAR_SKINNERS = SKINNERS
from bonevat.encode.bones import encode_dqs, encode_lbs, encode_matrix

SECTION = "## Decoder and reference throughput (verify)"
SIDE_SECTION = "## Measuring at the speed of numpy: decoder, accuracy pass, verify (before / after)"
ENCODERS = {"lbs": encode_lbs, "matrix": encode_matrix, "dqs": encode_dqs}


def neighbour_bones(rng, vertices: int, bones: int) -> np.ndarray:
    """(V, 4) a bone and its three neighbours along a chain, as a skin weights a vertex to the bones
    near it (the random rig's uniform 4 of B bones is the worst case for the linear skinners'
    blocks, which share bones between vertices)."""
    first = rng.integers(0, bones, size=vertices)
    return np.stack([first, (first + 1) % bones, (first + 2) % bones, (first - 1) % bones], axis=1)


def run(vertices: int, frames: int, bones: int, repeat: int, layout: str = "random") -> dict:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(frames, bones, 4))
    deltas = compose_trs(rng.normal(size=(frames, bones, 3)), q, np.ones((frames, bones, 3)))
    pivots = rng.normal(size=(bones, 3))
    p32 = pivots.astype(np.float32)
    t32 = {m: enc(deltas, pivots)[0].astype(np.float32) for m, enc in ENCODERS.items()}
    pos = rng.normal(size=(vertices, 3))
    nrm = pos / np.linalg.norm(pos, axis=1, keepdims=True)
    b = rng.integers(0, bones, size=(vertices, 4))
    if layout == "neighbours":
        b = neighbour_bones(rng, vertices, bones)
    w = rng.dirichlet(np.ones(4), size=vertices)
    pos32, nrm32, w32 = pos.astype(np.float32), nrm.astype(np.float32), w.astype(np.float32)
    chunk = 8
    out = {}
    paths = []
    for mode in ENCODERS:
        kinds = [("specification", SPEC_SKINNERS), ("fast gathers", FAST_SKINNERS)]
        kinds.append(("linear", LINEAR_SKINNERS))
        kinds.append(("SKINNERS: compiled", SKINNERS))
        for kind, skinners in kinds:
            label = f"decoder {mode}, {kind} (float32, positions + normals)"
            fn = skinners[mode]
            paths.append((label, lambda s, fn=fn, t=t32[mode]: fn(pos32, nrm32, b, w32, t[s], p32)))
    paths.append(("reference (float64 matrices, positions)", lambda s: skin_matrices(pos, b, w, deltas[s])))
    for label, fn in paths:
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            for f0 in range(0, frames, chunk):
                fn(slice(f0, f0 + chunk))
            times.append(time.perf_counter() - t0)
        med = statistics.median(times)
        out[label] = (med, vertices * 4 * frames / med)
    return out


# --- before / after, in child processes (bench/_baseline.py) ---


def worker(args: list[str]) -> dict:
    """One measurement with whichever bonevat is on the path; uses only APIs both versions have."""
    what = args[0]
    if what == "decoder":  # SKINNERS (what evaluate and verify call), float32, positions + normals
        vertices, frames, bones, layout = int(args[1]), int(args[2]), int(args[3]), args[4]
        rng = np.random.default_rng(0)
        shape = (frames, bones)
        deltas = compose_trs(rng.normal(size=(*shape, 3)), rng.normal(size=(*shape, 4)), np.ones((*shape, 3)))
        pivots = rng.normal(size=(bones, 3))
        pos = rng.normal(size=(vertices, 3)).astype(np.float32)
        nrm = pos / np.linalg.norm(pos, axis=1, keepdims=True)
        b = rng.integers(0, bones, size=(vertices, 4))
        if layout == "neighbours":
            b = neighbour_bones(rng, vertices, bones)
        w = rng.dirichlet(np.ones(4), size=vertices).astype(np.float32)
        out = {}
        for mode, enc in ENCODERS.items():
            t32 = enc(deltas, pivots)[0].astype(np.float32)
            fn, p32 = SKINNERS[mode], pivots.astype(np.float32)
            fn(pos, nrm, b, w, t32[:16], p32)  # warm (imports, caches)
            t0 = time.perf_counter()
            for f0 in range(0, frames, 16):
                fn(pos, nrm, b, w, t32[f0 : f0 + 16], p32)
            out[f"{mode}_per_s"] = vertices * 4 * frames / (time.perf_counter() - t0)
        return out
    if what == "accuracy":  # the bake with its accuracy pass timed apart
        import importlib

        import bonevat.bake as bake_module

        # bake() calls clip_errors from its precision stage (before the stages, from bake.py)
        try:
            caller = importlib.import_module("bonevat.stages.precision")
        except ImportError:
            caller = bake_module
        spent = [0.0]
        inner = caller.clip_errors

        def timed(*a, **k):
            t0 = time.perf_counter()
            r = inner(*a, **k)
            spent[0] += time.perf_counter() - t0
            return r

        caller.clip_errors = timed
        t0 = time.perf_counter()
        # 30 fps forced: the same frames before and after per-clip rates; args[2]: the mode (lbs)
        mode = args[2] if len(args) > 2 else "lbs"
        result = bake_module.bake(args[1], bake_module.BakeOptions(fps=30.0, mode=mode))
        return {
            "bake_s": time.perf_counter() - t0,
            "accuracy_s": spent[0],
            "precision": result.precision,
            "texture_drift": result.texture_drift,
        }
    if what == "verify":
        from bonevat.verify import verify

        t0 = time.perf_counter()
        report = verify(args[1])
        d = report.to_dict()
        return {"verify_s": time.perf_counter() - t0, "max_rel_error": d["max_rel_error"]}
    raise SystemExit(f"unknown worker {what}")


def side_by_side(against: str, rounds: int, write: Path | None, quick: bool) -> str:
    from _baseline import interleaved, medians, sources
    from _harness import machine_info
    from bench_bake import LibrarySpec, library_glb

    from bonevat.bake import BakeOptions, bake
    from bonevat.output import write_bake

    root = Path(__file__).resolve().parents[1]
    work = root / "build" / "bench-measure"
    work.mkdir(parents=True, exist_ok=True)
    script = Path(__file__).resolve()
    srcs = sources(against)
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    lib = LibrarySpec(32, 10, 60, 300) if quick else LibrarySpec(128, 100, 300, 1500)
    long_clip = 65 if quick else 262  # frame intervals: 4× the 1× of bench_memory (BrainStem's is 16×)
    char = LibrarySpec(18, 1, long_clip, 4000 if quick else 34159, 30.0, 1.0 / 30.0, normals=True)
    lib_path, char_path = work / "library.glb", work / f"character-{long_clip}.glb"
    if not lib_path.exists():
        lib_path.write_bytes(library_glb(lib))
    if not char_path.exists():
        char_path.write_bytes(library_glb(char))
    folders = {}
    soldier = root / "tests" / "assets" / "Soldier.glb"
    for name, src in (("Soldier", soldier), ("character", char_path)):
        folder = work / f"bake-{name}"
        if not (folder / "bonevat.json").exists():
            write_bake(bake(src, BakeOptions()), folder)
        folders[name] = folder
    rows = []
    char_dir = folders["character"]
    jobs = [
        ("decoder, random bones", ["decoder", "20000", "64", "64", "random"], max(rounds, 3)),
        ("decoder, neighbouring bones", ["decoder", "20000", "64", "64", "neighbours"], max(rounds, 3)),
        ("accuracy pass on the library", ["accuracy", str(lib_path)], rounds),
        ("verify Soldier", ["verify", str(folders["Soldier"])], rounds),
        (f"verify the BrainStem-sized character, {long_clip + 1} frames", ["verify", str(char_dir)], rounds),
    ]
    results = {}
    for label, args, n in jobs:
        log(f"{label} ({n} rounds) ...")
        res = interleaved(srcs, script, args, n)
        results[label] = {k: medians(v) for k, v in res.items()}
        log(f"  {json.dumps(results[label])}")
    before, now = list(srcs)
    lines = [SIDE_SECTION, ""]
    lines.append(
        f"`python bench/bench_verify.py --against {against} --write docs/benchmarks.md`: each measurement "
        f"in child processes importing `src/` of {before.split()[1].strip('()')} (before) or of this tree "
        "(now), interleaved round by round (`bench/_baseline.py`), medians; the ratio is the speed-up."
    )
    lines += ["", *machine_info(), ""]
    lines += ["| measurement | quantity | before | now | speed-up |", "|---|---|---:|---:|---:|"]

    def row(label, key, unit, faster_is_larger):
        b, a = results[label][before][key], results[label][now][key]
        ratio = (a / b) if faster_is_larger else (b / a)
        fmt = (lambda x: f"{x / 1e6:,.1f} M/s") if unit == "per_s" else (lambda x: f"{x:,.2f} s")
        rows.append(f"| {label} | {key} | {fmt(b)} | {fmt(a)} | {ratio:.2f}× |")

    for label in ("decoder, random bones", "decoder, neighbouring bones"):
        for mode in ENCODERS:
            row(label, f"{mode}_per_s", "per_s", True)
    row("accuracy pass on the library", "accuracy_s", "s", False)
    row("accuracy pass on the library", "bake_s", "s", False)
    for label in list(results)[3:]:
        row(label, "verify_s", "s", False)
    lines += rows
    text = "\n".join(lines) + "\n"
    (work / "side_by_side.json").write_text(json.dumps(results, indent=1))
    print(text)
    if write:
        write_sections(write, text)
    return text


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        print(json.dumps(worker(sys.argv[2:])))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=20000)
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--bones", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--write", type=Path, help="replace this section in a Markdown file (docs/benchmarks.md)")
    ap.add_argument("--against", help="a baseline commit: measure before / after side by side instead")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of each before / after measurement")
    layouts = ["random", "neighbours", "both"]
    ap.add_argument("--layout", default="random", choices=layouts, help="bones of a vertex")
    ap.add_argument("--quick", action="store_true", help="smaller inputs for --against (a smoke run)")
    args = ap.parse_args()
    if args.against:
        side_by_side(args.against, args.rounds, args.write, args.quick)
        return
    layouts = ["random", "neighbours"] if args.layout == "both" else [args.layout]
    flag = "" if args.layout == "random" else f" --layout {args.layout}"
    lines = [
        SECTION,
        "",
        f"`python bench/bench_verify.py{flag} --write docs/benchmarks.md`: {args.vertices} vertices × 4 "
        f"influences × {args.frames} frames of a {args.bones}-bone rig, all paths side by side in one run "
        f"(one run per layout of the bones per vertex), medians of {args.repeat}; numpy {np.__version__}, "
        f"{platform.machine()}, {os.cpu_count()} logical cores, load average {os.getloadavg()[0]:.1f} "
        "at the start (the machine is shared: compare paths within a table, as ratios).",
        "",
        "The specification is bonevat.decode.spec's skin_lbs / skin_matrix / skin_dqs; fast gathers are "
        "skin_*_fast, the same numbers bit for bit; SKINNERS (what evaluate, verify and the bake's accuracy "
        "pass call) is the compiled skinners (bonevat.decode.compiled, tests/test_compiled_decode.py); "
        "linear is skin_lbs_linear / skin_matrix_linear (per-bone matrices blended by BLAS products) and "
        "skin_dqs_linear (per-bone dual quaternions, sign-flipped per frame for each vertex's first bone, "
        "blended by BLAS products, then normalised and applied per vertex), each equal to the "
        "specification within a derived float32 bound (tests/test_fastdecode.py); rigs whose vertices "
        "share few bones go to the fast gathers instead (random: 4 of the 64 bones drawn per vertex, the "
        "linear skinners' worst case; neighbours: a bone and its three neighbours along a chain, as a "
        "skin weights a vertex to the bones near it).",
    ]
    for layout in layouts:
        res = run(args.vertices, args.frames, args.bones, args.repeat, layout)
        lines += [
            "",
            f"Bones per vertex: {layout}.",
            "",
            "| path | median s | vertex-influence evaluations / s | ratio | × its mode's specification "
            "| × its mode's fast gathers |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        base, spec, gathers = None, {}, {}
        for label, (med, rate) in res.items():
            base = base or rate
            mode = label.split(",")[0]
            spec.setdefault(mode, rate)  # the specification's row comes first in each mode
            if "fast gathers" in label:
                gathers[mode] = rate
            own = f"{rate / spec[mode]:.2f}×" if label.startswith("decoder") else "—"
            fast = f"{rate / gathers[mode]:.2f}×" if mode in gathers else "—"
            lines.append(f"| {label} | {med:.3f} | {rate:,.0f} | {rate / base:.2f}× | {own} | {fast} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        write_sections(args.write, text)  # the sections after it stay


if __name__ == "__main__":
    main()
