"""The decoder and verify against an earlier commit, side by side in one run (bench/_baseline.py).

    python bench/bench_decoder.py --against 4f82ed1 --write docs/benchmarks.md

Each measurement runs in a child process per source (the commit and the working tree), the order
alternating round by round, with one BLAS thread (OPENBLAS_NUM_THREADS=OMP_NUM_THREADS=MKL_NUM_THREADS=1
for both); medians of the rounds, wall time and the process's CPU time beside it.

- decoder: ``bonevat.decode.SKINNERS`` (what evaluate, verify and the bake's accuracy pass call) on
  20,000 vertices × 4 influences (a bone and its neighbours along a chain of 64) × 64 frames, every
  frame in one call, float32 texels of a float bake and of a half bake (rounded to float16, read as
  float32 as a GPU reads them), positions + normals and positions alone. Rates are vertex-influence
  evaluations (vertices × 4 × frames) per second; the first call (compiling or loading the kernels)
  is not timed. Minor page faults per timed call (ru_minflt, median) say whether a call's outputs
  (30.7 MB with normals) came as fresh pages, which a one-off caller pays for, or as memory that
  the allocator kept from the previous call's, as a caller decoding chunk after chunk gets it.
- verify: ``bonevat verify`` on bench/heldout.py's character (34,158 vertices, 18 bones, one 34.88 s
  clip) baked once by the working tree at ``--fps 75`` (twice its key rate; with the matrix sampling
  path, as the rigid path poses this character wrongly on these commits), each source verifying the
  same bake in a fresh process: wall, CPU and peak resident memory of that process (ru_maxrss),
  after one unmeasured verify by each source that
  fills the run's numba cache (a folder of its own, NUMBA_CACHE_DIR), so the rounds load the kernels
  rather than compile them. ``--verify-against`` measures verify against another commit than the
  decoder's ``--against`` (a later one whose verify runs in minutes rather than a quarter of an
  hour); the verify table names the commit it ran.

``--decoder-only`` measures the decoder alone and writes its own section (DECODER_SECTION), leaving
the section of the decoder and verify as it is. ``--verify-only`` measures verify alone into
VERIFY_SECTION, on the 75-fps bake and (``--verify-default``) on the default bake of the same
character too (its key rate's multiple that the rate search chooses: 6,541 frames), baked once by
the working tree as it bakes by default.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import _baseline  # noqa: E402
from _docs import write_sections  # noqa: E402
from _harness import machine_info, markdown_table  # noqa: E402

SECTION = "## Compiled decoder and verify against the commit before (side by side)"
DECODER_SECTION = "## Compiled decoder alone against a commit (side by side)"
VERIFY_SECTION = "## verify of the held-out character against a commit (side by side)"
ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _lower_first(text: str) -> str:
    return text[:1].lower() + text[1:]


def _decoder(vertices: int, frames: int, bones: int, repeat: int) -> dict:
    import numpy as np

    from bonevat.anim.transforms import compose_trs
    from bonevat.decode import SKINNERS
    from bonevat.encode.bones import encode_dqs, encode_lbs, encode_matrix

    rng = np.random.default_rng(0)
    shape = (frames, bones)
    deltas = compose_trs(rng.normal(size=(*shape, 3)), rng.normal(size=(*shape, 4)), np.ones((*shape, 3)))
    pivots = rng.normal(size=(bones, 3))
    p32 = pivots.astype(np.float32)
    pos = rng.normal(size=(vertices, 3)).astype(np.float32)
    nrm = (pos / np.linalg.norm(pos, axis=1, keepdims=True)).astype(np.float32)
    first = rng.integers(0, bones, size=vertices)
    b = np.stack([first, (first + 1) % bones, (first + 2) % bones, (first - 1) % bones], axis=1)
    w = rng.dirichlet(np.ones(4), size=vertices).astype(np.float32)
    out = {}
    for mode, enc in (("lbs", encode_lbs), ("matrix", encode_matrix), ("dqs", encode_dqs)):
        t32 = enc(deltas, pivots)[0].astype(np.float32)
        for precision, tx in (("float", t32), ("half", t32.astype(np.float16).astype(np.float32))):
            for what, normals in (("positions + normals", nrm), ("positions", None)):
                fn = SKINNERS[mode]
                fn(pos, normals, b, w, tx, p32)  # first call: imports, compiling or loading kernels
                walls, cpus, faults = [], [], []
                for _ in range(repeat):
                    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
                    c0, t0 = time.process_time(), time.perf_counter()
                    fn(pos, normals, b, w, tx, p32)
                    walls.append(time.perf_counter() - t0)
                    cpus.append(time.process_time() - c0)
                    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
                n = vertices * 4 * frames
                key = f"{mode}|{precision}|{what}"
                out[key + "|wall"] = n / statistics.median(walls)
                out[key + "|cpu"] = n / statistics.median(cpus)
                out[key + "|faults"] = statistics.median(faults)
    return out


def worker(args: list[str]) -> dict:
    if args[0] == "decoder":
        return _decoder(*(int(a) for a in args[1:4]), repeat=int(args[4]))
    raise ValueError(args[0])


def _bake_heldout(folder: Path, default: bool = False) -> Path:
    """bench/heldout.py's character baked by the working tree at --fps 75 into folder/out (default:
    as ``bonevat bake`` bakes it by default, into folder/default)."""
    glb = folder / "heldout.glb"
    if not glb.exists():
        subprocess.run([sys.executable, str(HERE / "heldout.py"), str(glb)], check=True, capture_output=True)
    if default:
        out = folder / "default"
        env = dict(os.environ, PYTHONPATH=str(_baseline.REPO / "src"), **ONE_THREAD)
        cmd = [sys.executable, "-m", "bonevat.cli", "bake", str(glb), "-o", str(out)]
        subprocess.run(cmd, check=True, capture_output=True, env=env)
        return out
    script = (
        "import sys, bonevat.sample as s\n"
        "s.RIGID_MIN_BONE_FRAMES = 1 << 62  # the matrix path (the rigid path's pose on main is wrong here)\n"
        "from bonevat.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    out = folder / "out"
    env = dict(os.environ, PYTHONPATH=str(_baseline.REPO / "src"), **ONE_THREAD)
    cmd = [sys.executable, "-c", script, "bake", str(glb), "-o", str(out), "--fps", "75"]
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return out


def _verify(src: Path, out: Path) -> dict:
    """verify of ``out`` by the bonevat under ``src`` in a fresh process: wall, CPU, peak RSS."""
    env = dict(os.environ, PYTHONPATH=str(src), **ONE_THREAD)
    report_path, err_path = out.parent / f"{out.name}.json", out.parent / f"{out.name}.err"
    with report_path.open("w") as stdout, err_path.open("w") as stderr:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "bonevat.cli", "verify", str(out), "--json"],
            env=env,
            stdout=stdout,
            stderr=stderr,
        )
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) not in (0, 1):
        raise RuntimeError(f"verify under {src}: {err_path.read_text()[-2000:]}")
    report = json.loads(report_path.read_text())
    return {
        "wall": wall,
        "cpu": usage.ru_utime + usage.ru_stime,
        "rss": usage.ru_maxrss / 1024,
        "max_rel_error": report["max_rel_error"],
        "p99_rel_error": report["p99_rel_error"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", default="4f82ed1")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of the decoder measurement")
    ap.add_argument("--verify-rounds", type=int, default=2)
    ap.add_argument("--verify-against", help="the commit verify is measured against (default: --against)")
    ap.add_argument("--repeat", type=int, default=5, help="timed calls per decoder measurement")
    ap.add_argument("--vertices", type=int, default=20000)
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--bones", type=int, default=64)
    ap.add_argument("--decoder-only", action="store_true", help="the decoder alone, into DECODER_SECTION")
    ap.add_argument("--verify-only", action="store_true", help="verify alone, into VERIFY_SECTION")
    ap.add_argument("--verify-default", action="store_true", help="verify the default bake too")
    ap.add_argument("--write", type=Path)
    ap.add_argument("--worker", nargs=argparse.REMAINDER)
    a = ap.parse_args()
    if a.worker is not None:
        print(json.dumps(worker(a.worker)))
        return
    os.environ.update(ONE_THREAD)
    # one numba cache for the run's children, filled by their first calls (which are not timed)
    cache = tempfile.TemporaryDirectory(prefix="bonevat-numba-")
    os.environ["NUMBA_CACHE_DIR"] = cache.name
    started = time.time()
    load0 = os.getloadavg()[0]
    srcs = _baseline.sources(a.against)
    labels = list(srcs)
    args = ["decoder", str(a.vertices), str(a.frames), str(a.bones), str(a.repeat)]
    dec = (
        {}
        if a.verify_only
        else {
            k: _baseline.medians(v)
            for k, v in _baseline.interleaved(srcs, Path(__file__), args, a.rounds).items()
        }
    )
    vsrcs = {} if a.decoder_only else _baseline.sources(a.verify_against or a.against)
    vlabels = list(vsrcs)
    bakes = ["75 fps"] + (["default"] if a.verify_default else [])
    ver: dict[tuple, list[dict]] = {(b, label): [] for b in bakes for label in vlabels}
    if vlabels:
        with tempfile.TemporaryDirectory() as tmp:
            outs = {"75 fps": _bake_heldout(Path(tmp))}
            if a.verify_default:
                outs["default"] = _bake_heldout(Path(tmp), default=True)
            # unmeasured: the working tree's kernels (and a --verify-against commit's) compiled into the cache
            for label in vlabels:
                _verify(vsrcs[label], outs["75 fps"])
            for r in range(a.verify_rounds):
                for b in bakes:
                    for label in vlabels if r % 2 == 0 else vlabels[::-1]:
                        ver[b, label].append(_verify(vsrcs[label], outs[b]))
    load1 = os.getloadavg()[0]
    before, now = labels
    rows = []
    for key in [k for k in dec.get(now, {}) if k.endswith("|wall")]:
        mode, precision, what, _ = key.split("|")
        b_w, n_w = dec[before][key], dec[now][key]
        b_c, n_c = dec[before][key[:-4] + "cpu"], dec[now][key[:-4] + "cpu"]
        rows.append(
            [
                f"{mode}, {precision} bake, {what}",
                f"{b_w / 1e6:.1f} M/s",
                f"{n_w / 1e6:.1f} M/s",
                f"{b_c / 1e6:.1f} M/s",
                f"{n_c / 1e6:.1f} M/s",
                f"{n_w / b_w:.1f}×",
                f"{n_c / b_c:.1f}×",
                f"{dec[before][key[:-4] + 'faults']:.0f} / {dec[now][key[:-4] + 'faults']:.0f}",
            ]
        )
    dec_table = markdown_table(
        [
            "decoder (SKINNERS)",
            f"{before} wall",
            "now wall",
            f"{before} CPU",
            "now CPU",
            "wall ×",
            "CPU ×",
            "minor faults per call (before / now)",
        ],
        rows,
    )
    vrows = []
    for b, label in ver:
        runs = ver[b, label]
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        vrows.append(
            [
                f"{b}: {label}" if a.verify_default else label,
                f"{med['wall']:.1f} s",
                f"{med['cpu']:.1f} s",
                f"{med['rss']:.0f} MiB",
                f"{med['max_rel_error']:.3e}",
                f"{med['p99_rel_error']:.3e}",
                ", ".join(f"{r['wall']:.1f}" for r in runs),
            ]
        )
    ver_table = markdown_table(
        [
            "verify, heldout character" + ("" if a.verify_default else " at 75 fps"),
            "wall",
            "CPU",
            "peak RSS",
            "max rel",
            "p99 rel",
            "rounds' wall s",
        ],
        vrows,
    )
    how = _lower_first(__doc__.split("\n", 4)[4].strip())
    if a.decoder_only:
        how = _lower_first(__doc__.split("\n", 4)[4].split("\n- verify:")[0].strip())
    if a.verify_only:
        parts = __doc__.split("\n", 4)[4].split("\n- ")
        how = _lower_first(parts[0].strip()) + "\n\n- " + parts[2].split("\n\n``--decoder-only``")[0].strip()
        how += "\n- " + " ".join(__doc__.split("``--verify-only``")[1].split())
        how = how.replace("measures verify alone into VERIFY_SECTION,", "``--verify-only``: verify alone,")
    section = DECODER_SECTION if a.decoder_only else VERIFY_SECTION if a.verify_only else SECTION
    text = "\n".join(
        [
            section,
            "",
            f"`python bench/bench_decoder.py --against {a.against}"
            + (" --decoder-only" if a.decoder_only else "")
            + (" --verify-only" if a.verify_only else "")
            + (" --verify-default" if a.verify_default else "")
            + (f" --rounds {a.rounds}" if a.rounds != 3 else "")
            + (f" --verify-against {a.verify_against}" if a.verify_against else "")
            + (f" --verify-rounds {a.verify_rounds}" if a.verify_rounds != 2 and not a.decoder_only else "")
            + " --write docs/benchmarks.md` "
            f"({(time.time() - started) / 60:.1f} minutes): {how}",
            "",
            *machine_info(),
            f"- load average (1 min) at the start {load0:.1f}, at the end {load1:.1f} (the machine's 2 cores "
            "are shared with other work: the CPU columns move far less with it than the wall columns)",
            (
                f"- decoder: medians of {a.rounds} rounds of {a.repeat} calls each; "
                if not a.verify_only
                else "- "
            )
            + ("" if a.decoder_only else f"verify: medians of {a.verify_rounds} rounds"),
            "",
            *([] if a.verify_only else [dec_table, ""]),
            *([] if a.decoder_only else [ver_table, ""]),
        ]
    )
    print(text)
    if a.write:
        write_sections(a.write, text)


if __name__ == "__main__":
    main()
