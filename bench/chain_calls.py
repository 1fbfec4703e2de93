"""verify's chain kernel alone, on one of its calls, by the parts each call measures.

``python bench/chain_calls.py BAKE_FOLDER [--repeat N]`` runs ``bonevat verify`` on the folder in this
process, keeps the arguments of the first :func:`bonevat.kernels.linear.chain_kernel` call, then calls
the kernel again on them N times per variant: as verify called it, without the velocity figures,
without the normal figures, without both, without the root motion's moves of the states, with every
state blended (``shared`` off), and with each vertex blended alone (no runs of vertices sharing
their influence lists: :data:`bonevat.verify_kernel.SETS` off). It prints the median process (CPU)
time of each variant and per vertex: where a call's time goes (the velocity states and their error,
the normals, a state's blend) without a profiler's overhead, so a change to the kernel can be
weighed before a whole verify bench.
The variants overwrite the call's outputs, which nothing reads afterwards; no figure is reported.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import numpy as np

import bonevat.verify_kernel as verify_kernel
from bonevat.cli import main as cli_main


def first_call(folder: str) -> tuple:
    """The arguments of verify's first chain_kernel call on the bake in ``folder``."""
    calls: list[tuple] = []
    kernel = verify_kernel.chain_kernel

    def keep(*args):
        if not calls:
            calls.append(args)
        return kernel(*args)

    verify_kernel.chain_kernel = keep
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
            cli_main(["verify", folder, "--json"])
    finally:
        verify_kernel.chain_kernel = kernel
    if not calls:
        raise SystemExit(f"{folder}: verify made no chain_kernel call (too small for the kernels?)")
    return calls[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    mesh, tables, curves, flags, outputs = first_call(a.folder)
    times, normals, velocity, roots, dt, shared, segments = flags
    vertices = mesh[0].shape[0]
    print(
        f"{vertices:,} vertices, {times} times (width {tables[0].shape[2]}), normals {normals}, "
        f"velocity {velocity}, roots {roots}"
    )
    *lists, runs = mesh[-1]
    alone = (*mesh[:-1], (*lists, np.zeros_like(runs)))  # every vertex blended alone
    print(f"runs: {int((runs == 1).sum()):,}, holding {int((runs > 0).sum()):,} vertices")
    variants = {
        "as verify calls it": (normals, velocity, roots, shared, mesh),
        "no velocity": (normals, False, roots, shared, mesh),
        "no normals": (False, velocity, roots, shared, mesh),
        "neither": (False, False, roots, shared, mesh),
        "no root moves": (normals, velocity, False, shared, mesh),
        "every state blended": (normals, velocity, roots, False, mesh),
        "each vertex alone": (normals, velocity, roots, shared, alone),
    }
    for name, (n, vel, moved, share, vertices_in) in variants.items():
        fl = (times, n, vel, moved, dt, share, segments)
        cpu = []
        for _ in range(a.repeat):
            t0 = time.process_time()
            verify_kernel.chain_kernel(vertices_in, tables, curves, fl, outputs)
            cpu.append(time.process_time() - t0)
        med = statistics.median(cpu)
        print(f"{name:>20}: {med * 1e3:8.1f} ms CPU, {med / vertices * 1e6:6.2f} µs a vertex")


if __name__ == "__main__":
    main()
