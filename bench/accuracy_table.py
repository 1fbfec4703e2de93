"""Measure every shared asset × texture precision with `bonevat verify` and write docs/accuracy.md.

    python bench/accuracy_table.py --write docs/accuracy.md

Figures are relative to each mesh's bounding-box diagonal; the worst mesh of each clip counts.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
from pathlib import Path

import numpy as np
from _docs import write_sections

from bonevat import __version__
from bonevat.bake import BakeOptions, bake
from bonevat.output import write_bake
from bonevat.verify import P99_SHARE, SOURCES, explain, verify

ASSETS = Path(__file__).resolve().parents[1] / "tests" / "assets"
NAMES = ["RiggedSimple", "CesiumMan", "Soldier", "RobotExpressive"]


def measure(tmp: Path) -> list[dict]:
    rows = []
    for name in NAMES:
        src = ASSETS / f"{name}.glb"
        for precision in ("half", "float", "auto"):
            result = bake(src, BakeOptions(precision=precision))
            out = write_bake(result, tmp / f"{name}-{precision}")
            report = verify(out)
            d = report.to_dict()
            rows.append(
                {
                    "asset": name,
                    "asked": precision,
                    "precision": result.precision,
                    "pass": d["pass"],
                    "max": d["max_rel_error"],
                    "p99": d["p99_rel_error"],
                    "mid_max": d["midpoints"]["max_rel_error"],
                    "sources": d["sources"],
                    "explain": explain(report),
                    "texture_bytes": result.texture_bytes,
                }
            )
            print(
                f"{name:16} {precision:5} → {result.precision:5} max {rows[-1]['max']:.2e} "
                f"p99 {rows[-1]['p99']:.2e} {'pass' if d['pass'] else 'FAIL'}"
            )
    return rows


def document(rows: list[dict]) -> str:
    tol = 2e-3
    lines = [
        "# Accuracy of the shared assets",
        "",
        "Every shared asset baked at each `--precision`, then measured by `bonevat verify` against",
        "the source rig skinned in float64 from its animation curves (see `bonevat.verify`). Figures are",
        "distances relative to each mesh's bounding-box diagonal, the worst mesh and clip counting;",
        f"the budget is max ≤ {tol:.0e} and p99 ≤ {tol * P99_SHARE:.0e} at the sampled frames. The error",
        "sources are successive steps from the rig to the GPU result (largest per-vertex step, relative).",
        "",
        f"Measured with bonevat {__version__}, numpy {np.__version__}, Python {platform.python_version()}.",
        "Regenerate with `python bench/accuracy_table.py --write docs/accuracy.md`.",
        "",
        "| asset | --precision | texture | bytes | max | p99 | verdict | midpoint max | "
        + " | ".join(SOURCES)
        + " |",
        "|---|---|---|---:|---:|---:|---|---:|" + "---:|" * len(SOURCES),
    ]
    for r in rows:
        lines.append(
            f"| {r['asset']} | {r['asked']} | {'RGBA16F' if r['precision'] == 'half' else 'RGBA32F'} | "
            f"{r['texture_bytes']:,} | {r['max']:.2e} | {r['p99']:.2e} | {'pass' if r['pass'] else 'over'} | "
            f"{r['mid_max']:.2e} | " + " | ".join(f"{r['sources'][s]:.1e}" for s in SOURCES) + " |"
        )
    lines += ["", "## Where a bake is over budget, and why", ""]
    for r in rows:
        if not r["pass"]:
            lines.append(f"**{r['asset']}, --precision {r['asked']}**")
            lines.append("")
            lines += [f"- {x}" for x in r["explain"] if "sampled frames" in x]
            lines.append("")
    lines += [
        "## Reading the table",
        "",
        "- `precision` is float16 rounding of the stored pivot motion and quaternion. It is what",
        "  `--precision auto` watches: auto keeps float16 only while this step stays within 1e-3 (max)",
        "  and 2.5e-4 (p99) of every mesh's diagonal.",
        "- `weights` is the UNORM8 vertex-colour weight layout: a weight rounds by up to half of 1/255,",
        "  which moves a vertex by that fraction of the distance between where its bones place it. Small",
        "  meshes driven by bones that separate (a visor between head and neck) show it most. With",
        "  `--weight-bits 16` (UNORM16 COLOR_0, for engines that keep 16-bit vertex colours) Soldier",
        "  passes at 4e-6 of the diagonal (tests/test_verify.py).",
        "- `interpolation` is zero at the sampled frames by construction; the midpoint column shows it:",
        "  bones interpolate in mesh space, so a bone swinging on an arc cuts the chord between frames.",
        "  Raise `--fps` for fast motion.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="write the Markdown document here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = measure(Path(tmp))
    text = document(rows)
    if args.write:
        write_sections(args.write, text)  # the sections other benches wrote there stay
        print(f"wrote {args.write}")
    else:
        print(text)


if __name__ == "__main__":
    main()
