"""Frame rates per clip: the old fixed 30 fps default against the rates chosen by measurement.

    python bench/bench_rates.py --write docs/frame-rates.md
    python bench/bench_rates.py --assets RiggedSimple,CesiumMan     # a quicker run

Every shared asset is baked twice in one run, ``--fps 30`` (the default before rates were chosen
per clip) and the default, and both bakes are measured by ``bonevat verify`` (the whole chain at
the sampled frames and halfway between them). Per clip: frames, rate, the verify figures at the
midpoints (worst mesh, relative to its diagonal, and relative to the character's diagonal) and the
bytes of its texels; per asset: texture bytes against vertex VAT for the same meshes and frames,
and the bake's median wall time with each (the rate stage's cost), interleaved.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from _harness import machine_info, markdown_table, source_state

from bonevat.bake import BakeOptions, bake
from bonevat.output import write_bake
from bonevat.tolerances import DEFAULT
from bonevat.verify import verify

ASSETS = Path(__file__).resolve().parents[1] / "tests" / "assets"
NAMES = ["RiggedSimple", "CesiumMan", "Soldier", "RobotExpressive"]
CONFIGS = {"30 fps": 30.0, "chosen": None}


def _mid(clip: dict) -> tuple[float, float]:
    m = clip.get("midpoints") or {}
    return m.get("max_rel_error", 0.0), m.get("p99_rel_error", 0.0)


def _scene_mid(report, clip_index: int, scene_diag: float) -> float:
    """The clip's largest midpoint distance (scene units, any mesh) over the character's diagonal."""
    c = report.clips[clip_index]
    worst = max((m.midpoints.max_error for m in c.meshes if m.midpoints), default=0.0)
    return worst / max(scene_diag, 1e-30)


def measure(name: str, tmp: Path, runs: int) -> dict:
    src = ASSETS / f"{name}.glb"
    times = {k: [] for k in CONFIGS}
    results = {}
    for r in range(runs):  # interleaved: the noise of the machine falls on both alike
        for label in CONFIGS if r % 2 == 0 else list(CONFIGS)[::-1]:
            t0 = time.perf_counter()
            results[label] = bake(src, BakeOptions(fps=CONFIGS[label]))
            times[label].append(time.perf_counter() - t0)
    out = {"times": {k: statistics.median(v) for k, v in times.items()}, "configs": {}}
    for label, result in results.items():
        folder = write_bake(result, tmp / f"{name}-{label.replace(' ', '')}")
        report = verify(folder)
        d = report.to_dict()
        clips = []
        for i, (c, dc) in enumerate(zip(result.clips, d["clips"], strict=True)):
            mx, p99 = _mid(dc)
            clips.append(
                {
                    "name": c.name,
                    "frames": c.frames,
                    "rate": c.rate,
                    "why": "--fps 30" if c.grid is None or c.grid.how == "forced" else c.grid.reason,
                    "mid_max": mx,
                    "mid_p99": p99,
                    "mid_scene": _scene_mid(report, i, result.scene_diagonal),
                    "bytes": result.clip_bytes(c),
                }
            )
        out["configs"][label] = {
            "clips": clips,
            "texture_bytes": result.texture_bytes,
            "vat_bytes": result.vertex_vat_bytes,
            "frames": sum(c.frames for c in result.clips),
            "precision": result.precision,
            "frames_max": d["max_rel_error"],
            "frames_p99": d["p99_rel_error"],
        }
        print(f"{name} {label}: {out['configs'][label]['frames']} frames, {result.texture_bytes:,} B")
    return out


def document(measured: dict[str, dict], runs: int, source: str) -> str:
    lines = [
        "# Frame rates chosen per clip",
        "",
        "`python bench/bench_rates.py --write docs/frame-rates.md`: every shared asset baked with "
        "`--fps 30` (the fixed default before rates were chosen per clip) and with the default, in "
        "one run, both measured by `bonevat verify`. The default grid of a clip is a multiple of its "
        "key rate (keys evenly spaced) or of 30/s, the smallest whose interpolation error halfway "
        f"between frames is within max {DEFAULT.interpolation_rel:.0e} and p99 "
        f"{DEFAULT.interpolation_p99_rel:.1e} of every mesh's diagonal (half of verify's budget: the "
        "other half is the frames' own error), capped at 240 fps "
        "(`bonevat.stages.grids`).",
        "",
        "Midpoint figures are verify's: the whole chain (weights, precision, interpolation) halfway "
        "between frames, the worst mesh relative to its own diagonal (max, p99) and the largest "
        "distance relative to the character's diagonal (scene).",
        "",
        *machine_info(),
        f"- source: {source}",
        "",
        "## Per asset",
        "",
    ]
    head = [
        "asset",
        "rates",
        "frames",
        "texture bytes",
        "× vertex VAT",
        "precision",
        "bake s (median)",
        "frames max / p99",
    ]
    rows = []
    for name, m in measured.items():
        for label, c in m["configs"].items():
            rows.append(
                [
                    name,
                    label,
                    f"{c['frames']:,}",
                    f"{c['texture_bytes']:,}",
                    f"{c['texture_bytes'] / c['vat_bytes']:.2%}",
                    c["precision"],
                    f"{m['times'][label]:.2f}",
                    f"{c['frames_max']:.2e} / {c['frames_p99']:.2e}",
                ]
            )
        ratio = m["times"]["chosen"] / m["times"]["30 fps"]
        rows.append([name, "chosen ÷ 30 fps", "", "", "", "", f"{ratio:.2f}×", ""])
    lines += [
        markdown_table(head, rows, right={2, 3, 4, 6}),
        "",
        f"Bake times: medians of {runs} "
        "interleaved runs of `bake()` (reading included, writing and verify not).",
        "",
    ]
    lines += ["## Per clip", ""]
    head = [
        "asset",
        "clip",
        "rates",
        "frames",
        "fps",
        "midpoint max",
        "midpoint p99",
        "scene max",
        "bytes",
        "why",
    ]
    rows = []
    for name, m in measured.items():
        for i in range(len(m["configs"]["chosen"]["clips"])):
            for label in CONFIGS:
                c = m["configs"][label]["clips"][i]
                rows.append(
                    [
                        name,
                        c["name"],
                        label,
                        str(c["frames"]),
                        f"{c['rate']:.2f}",
                        f"{c['mid_max']:.2e}",
                        f"{c['mid_p99']:.2e}",
                        f"{c['mid_scene']:.2e}",
                        f"{c['bytes']:,}",
                        c["why"],
                    ]
                )
    lines += [markdown_table(head, rows, right={3, 4, 5, 6, 7, 8}), ""]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", default=",".join(NAMES))
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--write", type=Path)
    args = ap.parse_args()
    source, _ = source_state()
    with tempfile.TemporaryDirectory() as tmp:
        measured = {n: measure(n, Path(tmp), args.runs) for n in args.assets.split(",")}
    text = document(measured, args.runs, source)
    print(text)
    if args.write:
        args.write.write_text(text)


if __name__ == "__main__":
    main()
