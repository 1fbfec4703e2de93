"""Where one ``bonevat bake`` spends its CPU time: the bake's stage functions wrapped, in one process.

Run from the repository root (the source on PYTHONPATH is the one measured)::

    python bench/bake_stages.py library.glb            # bench_bake.py's library, written by it
    PYTHONPATH=/path/to/other/src python bench/bake_stages.py library.glb

Each wrapped function adds its process CPU time (user + system) and its calls; nested functions are
counted in each of theirs (the rate search's sampling inside its differences inside the search), so
the rows overlap and do not sum. One BLAS thread; the bake writes to a temporary folder. A profile of
one run, not a side-by-side bench: run two sources back to back and read them together.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import functools
import importlib
import os
import sys
import tempfile
import time

#: module:function, as the bake calls them (a function imported by name is wrapped where it is used)
STAGES = [
    "bonevat.stages.inputs:read_inputs",
    "bonevat.bake:extracts_for_certain",
    "bonevat.bake:measured_grids",
    "bonevat.stages.grids:_interval_diffs",
    "bonevat.stages.grids:sample_deltas",
    "bonevat.stages.grids:sample_pose",
    "bonevat.stages.grids:proven_over",
    "bonevat.stages.grids:_sections",
    "bonevat.stages.grids:_predicted",
    "bonevat.bake:_sampled",
    "bonevat.bake:encode_texels",
    "bonevat.bake:choose_precision",
    "bonevat.output:write_bake",
    "bonevat.bake:bake",
]


def _wrap(spec: str, spent: dict, calls: collections.Counter) -> None:
    name, attr = spec.rsplit(":", 1)
    module = importlib.import_module(name)
    if not hasattr(module, attr):  # another source's stage names
        return
    fn = getattr(module, attr)
    label = f"{name.rsplit('.', 1)[-1]}.{attr}"

    @functools.wraps(fn)
    def timed(*args, **kwargs):
        c0 = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[label] += time.process_time() - c0
            calls[label] += 1

    setattr(module, attr, timed)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("source", help="the file to bake (default options)")
    args = ap.parse_args(argv)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    c0 = time.process_time()
    import bonevat.cli

    imported = time.process_time() - c0
    spent: dict[str, float] = collections.defaultdict(float)
    calls: collections.Counter = collections.Counter()
    for spec in STAGES:
        _wrap(spec, spent, calls)
    with tempfile.TemporaryDirectory(prefix="bonevat-stages-") as tmp:
        c1 = time.process_time()
        with open(os.devnull, "w") as quiet, contextlib.redirect_stdout(quiet):  # the bake's report
            rc = bonevat.cli.main(["bake", args.source, "-o", os.path.join(tmp, "out")])
        ran = time.process_time() - c1
    print(f"load average {os.getloadavg()[0]:.1f}; import {imported:.2f} s, bake command {ran:.2f} s CPU")
    for label, s in spent.items():
        print(f"  {label:40s} {s:7.2f} s  {calls[label]:6d} calls")
    return rc


if __name__ == "__main__":
    sys.exit(main())
