"""Throughput of the numpy decoder and of the float64 reference, in vertex-influence evaluations/s.

    python bench/bench_verify.py [--vertices 20000] [--frames 64] [--repeat 5]

All skin the same random vertices (4 influences each) over the same frames of a 64-bone rig, side
by side in one run; medians of the repeats. Decoder: float32 texels, the shaders' arithmetic, as the
specification's skin_lbs / skin_matrix / skin_dqs compute it and as their fast equivalents (what
SKINNERS, hence evaluate and verify, call: the same numbers bit for bit) do. Reference: float64 4×4
matrices blended per vertex (what verify compares to).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from bonevat.anim.transforms import compose_trs
from bonevat.decode import FAST_SKINNERS, SPEC_SKINNERS, skin_matrices
from bonevat.encode.bones import encode_dqs, encode_lbs, encode_matrix

SECTION = "## Decoder and reference throughput (verify)"
ENCODERS = {"lbs": encode_lbs, "matrix": encode_matrix, "dqs": encode_dqs}


def run(vertices: int, frames: int, bones: int, repeat: int) -> dict:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(frames, bones, 4))
    deltas = compose_trs(rng.normal(size=(frames, bones, 3)), q, np.ones((frames, bones, 3)))
    pivots = rng.normal(size=(bones, 3))
    p32 = pivots.astype(np.float32)
    t32 = {m: enc(deltas, pivots)[0].astype(np.float32) for m, enc in ENCODERS.items()}
    pos = rng.normal(size=(vertices, 3))
    nrm = pos / np.linalg.norm(pos, axis=1, keepdims=True)
    b = rng.integers(0, bones, size=(vertices, 4))
    w = rng.dirichlet(np.ones(4), size=vertices)
    pos32, nrm32, w32 = pos.astype(np.float32), nrm.astype(np.float32), w.astype(np.float32)
    chunk = 8
    out = {}
    paths = []
    for mode in ENCODERS:
        for kind, skinners in (("specification", SPEC_SKINNERS), ("fast", FAST_SKINNERS)):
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=20000)
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--bones", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--write", type=Path, help="replace this section in a Markdown file (docs/benchmarks.md)")
    args = ap.parse_args()
    res = run(args.vertices, args.frames, args.bones, args.repeat)
    lines = [
        SECTION,
        "",
        f"`python bench/bench_verify.py --write docs/benchmarks.md`: {args.vertices} vertices × 4 influences "
        f"× {args.frames} frames of a {args.bones}-bone rig, all paths side by side in one run, medians of "
        f"{args.repeat}; numpy {np.__version__}, {platform.machine()}, {os.cpu_count()} logical cores.",
        "",
        "The specification is decode.py's skin_lbs / skin_matrix / skin_dqs; fast is skin_*_fast, what "
        "SKINNERS (evaluate, verify) calls: the same numbers bit for bit (tests/test_fastdecode.py).",
        "",
        "| path | median s | vertex-influence evaluations / s | ratio | × its mode's specification |",
        "|---|---:|---:|---:|---:|",
    ]
    base, spec = None, {}
    for label, (med, rate) in res.items():
        base = base or rate
        mode = label.split(",")[0]
        spec.setdefault(mode, rate)  # the specification's row comes first in each mode
        own = f"{rate / spec[mode]:.2f}×" if label.startswith("decoder") else "—"
        lines.append(f"| {label} | {med:.3f} | {rate:,.0f} | {rate / base:.2f}× | {own} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        old = args.write.read_text() if args.write.exists() else ""
        head, _, rest = old.partition(SECTION)
        tail = rest[rest.find("\n## ") + 1 :] if "\n## " in rest else ""  # the sections after it stay
        head = head.rstrip()
        args.write.write_text((head + "\n\n" if head else "") + text + ("\n" + tail if tail else ""))


if __name__ == "__main__":
    main()
