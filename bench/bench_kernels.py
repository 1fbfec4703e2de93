"""The compiled kernels (bonevat.kernels) against the commit before them, side by side in one run.

Run from the repository root::

    python bench/bench_kernels.py                              # prints the Markdown section
    python bench/bench_kernels.py --write docs/benchmarks.md   # ... and replaces it there
    python bench/bench_kernels.py --quick                      # a smoke run (small inputs, 1 round)
    python bench/bench_kernels.py --only sample --write docs/benchmarks.md   # two rows, rerun alone
    python bench/bench_kernels.py --only fresh --write docs/benchmarks.md    # the fresh install's row
    python bench/bench_kernels.py --bakes --write docs/benchmarks.md  # the default bakes alone

Measured in child processes that import either the baseline commit's ``src/`` (``--against``,
default 4f82ed1, where issue 23 started) or the working tree's, alternating round by round
(bench/_baseline.py), every child with one BLAS thread (OMP/OPENBLAS/MKL_NUM_THREADS=1):

* sampling + ``lbs`` encoding of bench_bake.py's library, every clip at 30 fps (``sample_deltas``
  and ``encode_lbs`` timed per clip, wall and process CPU time, on the path a bake of the library
  takes, after one untimed clip that pays the imports and the kernels' loading);
* the default bake (``bonevat.bake.bake(path)``: rates chosen per clip, precision auto) of the
  library and of bench/heldout.py's character, and that character baked at 75 fps (twice its key
  rate, as bench_decoder.py's verify bakes it), wall and CPU time and the process's peak resident
  memory;
* a fresh install's first ``bonevat bake`` of CesiumMan: the command in a new process with an
  empty numba cache (``NUMBA_CACHE_DIR`` a new folder), compilation included.

The first is measured twice: sampled by ``sample_pose`` where the version has it (a rig without
shear's pose as its parts, the deltas' matrices left out: what the encoders read) and by
``sample_deltas`` (the matrices formed, as a bake samples: its weights chooser and accuracy pass read
them).

``--only sample`` measures these two alone and, with ``--write``, replaces those rows of the
section's table where the document has them, keeping the other rows, with a note under the table
that names the command which reran them; ``--only fresh`` does the same for the fresh install's row.

The working tree's children share one numba cache folder, filled before the rounds (``python -m
bonevat.jit`` and one unmeasured bake of each input), so the rounds measure a warm cache; the fresh
install is measured apart.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _baseline import checkout, interleaved, medians, resolve
from _docs import write_sections
from _harness import machine_info, markdown_table, run_measured

REPO = Path(__file__).resolve().parents[1]
BASELINE = "4f82ed1"
SECTION = "## Compiled kernels: sampling, encoding and the default bake against 4f82ed1"
#: what ``--bakes`` (the default bakes alone) writes, beside SECTION
BAKES_SECTION = "## The default bake against 4f82ed1"
THREADS = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def worker(kind: str, path: str) -> dict:
    """One measurement in this process (see the module's docstring)."""
    import pygltflib  # noqa: F401  (imported before any clock starts, in either version)

    clock, cpu = time.perf_counter, time.process_time
    if kind in ("stages", "stages-deltas"):
        from bonevat.io.gltf_reader import read_gltf
        from bonevat.rig import build_character

        scene = read_gltf(path)
        character = build_character(scene)
        pivots = character.skeleton.pivots
        out = {"s": 0.0, "cpu_s": 0.0, "bone_frames": 0}
        try:  # the path a bake of this input takes (bonevat.bake._work), where the version decides
            from bonevat.jit import kernels_for

            vertices = sum(m.vertex_count for m in character.meshes)
            frames = sum(round(c.duration * 30.0) + 1 for c in scene.clips)
            decided = kernels_for(vertices * frames)
        except ImportError:
            decided = contextlib.nullcontext()
        with decided:
            _stages(scene, character, pivots, out, matrices=kind == "stages-deltas")
        return out
    from bonevat.bake import BakeOptions, bake

    fps = float(kind.partition("@")[2] or 0) or None  # "bake@75": every clip at 75 fps
    t0, c0 = clock(), cpu()
    result = bake(path) if fps is None else bake(path, BakeOptions(fps=fps))
    out = {"s": clock() - t0, "cpu_s": cpu() - c0}
    out["bone_frames"] = result.character.skeleton.count * sum(c.frames for c in result.clips)
    out["frames"] = sum(c.frames for c in result.clips)
    out["peak_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def _stages(scene, character, pivots, out: dict, matrices: bool) -> None:
    """Every clip sampled and lbs-encoded: by ``sample_pose`` (the deltas' matrices left out where
    the rig allows) where the version has it and not ``matrices``, else by ``sample_deltas``."""
    from bonevat import sample as sampling
    from bonevat.encode.bones import ENCODERS
    from bonevat.sample import frame_grid

    sample = sampling.sample_deltas if matrices else getattr(sampling, "sample_pose", sampling.sample_deltas)
    clock, cpu = time.perf_counter, time.process_time
    # one clip first, untimed, in either version: imports (numba's among them) and the kernels'
    # loading from the cache are a bake's fixed cost, which the bake rows below include
    ENCODERS["lbs"](sample(character, scene.clips[0], frame_grid(scene.clips[0], 30.0).times), pivots)
    for clip in scene.clips:
        times = frame_grid(clip, 30.0).times
        t0, c0 = clock(), cpu()
        deltas = sample(character, clip, times)
        ENCODERS["lbs"](deltas, pivots)
        out["s"] += clock() - t0
        out["cpu_s"] += cpu() - c0
        out["bone_frames"] += deltas.shape[0] * deltas.shape[1]  # (F, B, 4, 4), a RigidPose's too


def _first_bake(src: Path, asset: Path, out: Path) -> dict:
    """`bonevat bake asset` in a fresh process with an empty numba cache."""
    with tempfile.TemporaryDirectory(prefix="bonevat-numba-") as cache:
        env = {**os.environ, **THREADS, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(src)}
        cmd = [sys.executable, "-m", "bonevat.cli", "bake", str(asset), "-o", str(out)]
        rc, wall, peak, cpu_s = run_measured(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if rc != 0:
            raise RuntimeError(f"{' '.join(cmd)} exited {rc}")
    return {"s": wall, "cpu_s": cpu_s, "peak_mib": peak}


#: the rows of sampling + encoding: as an encoder takes the poses (``sample_pose``, the deltas'
#: matrices left out), and as a bake samples them (``sample_deltas``, matrices formed)
SAMPLE_ROW = "library: sample + encode_lbs"
SAMPLE_DELTAS_ROW = "library: sample_deltas (matrices) + encode_lbs"
#: how the note under the table that names a rerun of the sampling rows begins
ONLY_NOTE = "The rows 'library: sample …' were rerun alone by"
#: the note's earlier wording, replaced too
ONLY_NOTES = (ONLY_NOTE, "The row 'library: sample + encode_lbs' was rerun alone by")
FRESH_ROW = "CesiumMan: `bonevat bake`, fresh process, empty numba cache"
#: how the note under the table that names a rerun of the fresh-install row begins
FRESH_NOTE = f"The row '{FRESH_ROW}' was rerun alone by"


def _replace_rows(path: Path, rows: list[list[str]], note: str, earlier: tuple[str, ...]) -> None:
    """In the section of ``path``, each table row whose label is one of ``rows``' replaced by it, and
    the note under the table that begins as one of ``earlier`` replaced by ``note``."""
    from _docs import split_sections

    text = path.read_text(encoding="utf-8")
    body = dict(split_sections(text)[1]).get(SECTION)
    if body is None:
        raise SystemExit(f"{path} has no section '{SECTION}' to replace a row of: run without --only")
    fresh = {r[0]: "| " + " | ".join(r) + " |" for r in rows}
    lines, placed = [], set()
    for line in body.splitlines():
        label = line.split("|")[1].strip() if line.startswith("| ") else None
        if line.startswith(earlier):
            continue
        if label in fresh:  # the rows measured, in their order, where the first of them was
            if not placed:
                lines += [fresh[r[0]] for r in rows]
            placed.add(label)
            continue
        lines.append(line)
    if not placed:
        raise SystemExit(f"{path}'s section '{SECTION}' has no row '{rows[0][0]}' to replace")
    at = max(i for i, line in enumerate(lines) if line.startswith("| ")) + 1
    lines[at:at] = ["", note]
    # the blank line under a note taken out goes with it
    lines = [line for i, line in enumerate(lines) if line or i == 0 or lines[i - 1]]
    write_sections(path, "\n".join(lines) + "\n")


def _m(x: float) -> str:
    return f"{x / 1e6:.2f} M"


def _s(x: float) -> str:
    return f"{x:.3f}" if x < 10 else f"{x:.1f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", nargs=2, metavar=("KIND", "PATH"), help=argparse.SUPPRESS)
    ap.add_argument("--against", default=BASELINE, help=f"the baseline commit (default {BASELINE})")
    ap.add_argument("--rounds", type=int, default=None, help="rounds per measurement (default 3)")
    ap.add_argument("--bake-rounds", type=int, default=None, help="rounds of the bakes (default --rounds)")
    ap.add_argument("--quick", action="store_true", help="a small library and character, 1 round")
    ap.add_argument(
        "--bakes",
        action="store_true",
        help=f"only the default bakes (library, held-out, held-out at 75 fps), written as '{BAKES_SECTION}'",
    )
    ap.add_argument("--json", type=Path, help="also write every round's figures to this JSON file")
    ap.add_argument("--write", type=Path, help="replace this section in a Markdown file (docs/benchmarks.md)")
    ap.add_argument(
        "--only",
        choices=["sample", "fresh"],
        help="measure only the library's sample + encode_lbs rows, or only CesiumMan's first bake of a "
        "fresh install (with --write: replace those rows alone)",
    )
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(*args.worker)))
        return 0
    os.environ.update(THREADS)
    rounds = args.rounds or (1 if args.quick else 3)
    bake_rounds = args.bake_rounds or rounds
    from bench_bake import FULL, QUICK, LibrarySpec, library_glb
    from heldout import heldout_glb

    spec = LibrarySpec(**(QUICK if args.quick else FULL))
    before = f"before ({resolve(args.against)[:7]})"
    srcs = {before: checkout(args.against), "now": REPO / "src"}
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    script = Path(__file__).resolve()
    results: dict[str, dict[str, list[dict]]] = {}
    load = [os.getloadavg()[0]]
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bonevat-kernels-") as tmp:
        tmp = Path(tmp)
        lib, held = tmp / "library.glb", tmp / "heldout.glb"
        lib.write_bytes(library_glb(spec))
        held.write_bytes(heldout_glb())
        os.environ["NUMBA_CACHE_DIR"] = str(tmp / "numba-cache")  # the working tree's warm cache
        env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
        subprocess.run([sys.executable, "-m", "bonevat.jit"], env=env, check=True, cwd=REPO)
        jobs = [
            (SAMPLE_ROW, "stages", lib),
            (SAMPLE_DELTAS_ROW, "stages-deltas", lib),
            ("library: default bake", "bake", lib),
        ]
        if args.only:
            jobs = jobs[:2] if args.only == "sample" else []
        else:
            jobs = jobs[1:] if args.bakes else jobs
        if not args.quick and not args.only:
            jobs.append(("heldout: default bake", "bake", held))
            jobs.append(("heldout: bake at 75 fps (twice its key rate)", "bake@75", held))
        for label, kind, path in jobs:
            n = rounds if kind == "stages" else bake_rounds
            log(f"{label}: warming, then {n} rounds × 2 sources ...")
            subprocess.run(
                [sys.executable, str(script), "--worker", kind, str(path)],
                env=env,
                check=True,
                cwd=REPO,
                capture_output=True,
            )
            results[label] = interleaved(srcs, script, [kind, str(path)], n)
            load.append(os.getloadavg()[0])
        first = {}
        if (not args.only and not args.bakes) or args.only == "fresh":
            log("CesiumMan: first bake of a fresh install ...")
            asset = REPO / "tests" / "assets" / "CesiumMan.glb"
            first = {
                label: [_first_bake(src, asset, tmp / f"cm{i}") for i in range(bake_rounds)]
                for label, src in srcs.items()
            }
            load.append(os.getloadavg()[0])
    total = time.perf_counter() - started
    if args.json:
        args.json.write_text(json.dumps({"results": results, "first": first}, indent=1))

    head = ["measurement", "", f"{before} wall s", "now wall s", "speed-up", f"{before} CPU s", "now CPU s"]
    head += [
        "CPU speed-up",
        "now bone-frames/s (wall)",
        "now bone-frames/s (CPU)",
        "before peak MiB",
        "now peak MiB",
    ]
    rows = []
    for label, runs in results.items():
        b, n = medians(runs[before]), medians(runs["now"])
        bf = n["bone_frames"]
        rows.append(
            [
                label,
                f"{bf:,.0f} bone-frames",
                _s(b["s"]),
                _s(n["s"]),
                f"{b['s'] / n['s']:.1f}×",
                _s(b["cpu_s"]),
                _s(n["cpu_s"]),
                f"{b['cpu_s'] / n['cpu_s']:.1f}×",
                _m(bf / n["s"]),
                _m(bf / n["cpu_s"]),
                f"{b['peak_mib']:.0f}" if "peak_mib" in b else "",
                f"{n['peak_mib']:.0f}" if "peak_mib" in n else "",
            ]
        )
    cmd = "python bench/bench_kernels.py" + "".join(" " + a for a in (sys.argv[1:] if argv is None else argv))
    if first:
        fb, fn = medians(first[before]), medians(first["now"])
        rows.append(
            [
                FRESH_ROW,
                "",
                _s(fb["s"]),
                _s(fn["s"]),
                f"{fb['s'] / fn['s']:.1f}×",
                _s(fb["cpu_s"]),
                _s(fn["cpu_s"]),
                f"{fb['cpu_s'] / fn['cpu_s']:.1f}×",
                "",
                "",
                f"{fb['peak_mib']:.0f}",
                f"{fn['peak_mib']:.0f}",
            ]
        )
    if args.only:
        loads = ", ".join(f"{x:.1f}" for x in load)
        # the note names what each row measures, as the table's own text does not
        what = (
            f"'{SAMPLE_ROW}' samples by `bonevat.sample.sample_pose` where the version has it (the "
            "deltas' matrices left out, formed at their first use) and `sample_deltas` where it does "
            f"not; '{SAMPLE_DELTAS_ROW}' by `sample_deltas` in both (the matrices formed: what a bake, "
            "whose weights chooser and accuracy pass read them, samples)."
        )
        if args.only == "fresh":
            what = "A new process with an empty numba cache (a folder of its own) bakes CesiumMan."
        opening, earlier = (ONLY_NOTE, ONLY_NOTES) if args.only == "sample" else (FRESH_NOTE, (FRESH_NOTE,))
        n = rounds if args.only == "sample" else bake_rounds
        note = (
            f"{opening} `{cmd}` ({total / 60:.1f} minutes, load average {loads} before and after): "
            f"medians of {n} round{'s' * (n != 1)}; the other rows are the run above's. {what}"
        )
        text = "\n".join([markdown_table(head, rows, right=set(range(2, len(head)))), "", note])
        print(text)
        if args.write:
            _replace_rows(args.write, rows, note, earlier)
        return 0
    frames = {label: medians(runs["now"]).get("frames") for label, runs in results.items()}
    short = before.split()[-1].strip("()")
    title = BAKES_SECTION if args.bakes else SECTION
    started = short == resolve(BASELINE)[:7]
    lines = [
        title if started else title.replace(BASELINE, short),
        "",
        f"`{cmd}` ({total / 60:.1f} minutes). Child processes importing {short} "
        f"{'(where issue 23 started) ' if started else ''}or the working tree, alternating round by round "
        f"(`bench/_baseline.py`), one BLAS thread each; medians of {rounds} round{'s' * (rounds != 1)} "
        f"(the bakes and the fresh install: {bake_rounds}), "
        "wall time beside process CPU time (user + system of the measuring process, which other work "
        "on a shared machine inflates far less). The library is bench_bake.py's "
        f"({spec.bones} bones, {spec.clips} clips of {spec.frames + 1} frames at 30 fps); its default "
        f"bake chooses rates per clip ({frames.get('library: default bake') or 0:,.0f} frames). The "
        "held-out-sized character is bench/heldout.py's (34,158 vertices, 18 bones, 1,309 LINEAR keys "
        f"over 34.88 s; {frames.get('heldout: default bake') or 0:,.0f} frames by the default bake, "
        f"{frames.get('heldout: bake at 75 fps (twice its key rate)') or 0:,.0f} at 75 fps). "
        "Peak memory is the measuring process's peak resident set (ru_maxrss), imports included. The "
        "working tree's rounds load the kernels from a warm numba cache"
        + (
            "." if args.bakes else "; the last row is a new process with an empty one (compilation included)."
        ),
        "",
        *machine_info(),
        f"- load average (1 min) before and after each measurement: {', '.join(f'{x:.1f}' for x in load)}",
        "",
        markdown_table(head, rows, right=set(range(2, len(head)))),
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        write_sections(args.write, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
