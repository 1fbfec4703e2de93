"""Blender's own USD export of the four repository characters, baked with the defaults and verified.

Run from the repository root::

    python bench/bench_usd_blender.py                          # prints the Markdown section
    python bench/bench_usd_blender.py --write docs/sources.md  # ... and writes it into the document

One Blender run imports each glTF character with bonevat's Blender import options and writes it
with ``bpy.ops.wm.usd_export`` (armatures and animation on; Soldier also turned Y up and written in
centimetres). Each stage is then baked with bonevat's defaults (the bake's own frame rate, 8-bit
weights) and verified with midpoints and ``--reference usd``. The CI test
(tests/test_usd_blender.py) bakes the same stages at 12 or 24 frames per second to stay quick;
this is the full run.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from _docs import write_sections

REPO = Path(__file__).resolve().parents[1]
ASSET_DIR = REPO / "tests" / "assets"
SECTION = "## Blender's USD export, baked and verified"

#: character → (file, exporter options beyond armatures and animation)
STAGES = {
    "RiggedSimple": ("RiggedSimple.usda", {}),
    "CesiumMan": ("CesiumMan.usdc", {}),
    "Soldier": (
        "Soldier.usdc",
        {
            "convert_orientation": True,
            "export_global_up_selection": "Y",
            "export_global_forward_selection": "NEGATIVE_Z",
            "convert_scene_units": "CENTIMETERS",
        },
    ),
    "RobotExpressive": ("RobotExpressive.usda", {}),
}

EXPORT = textwrap.dedent(
    """
    import json, sys, bpy
    from bonevat.reference.blender_worker import IMPORT_OPTIONS
    assets, out, stages = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
    for name, (file, options) in stages.items():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.import_scene.gltf(filepath=f"{assets}/{name}.glb", **IMPORT_OPTIONS)
        result = bpy.ops.wm.usd_export(filepath=f"{out}/{file}", export_armatures=True,
                                       export_animation=True, **options)
        assert "FINISHED" in result, (name, result)
    print("blender", bpy.app.version_string)
    """
)


def run(folder: Path) -> list[dict]:
    import json

    from bonevat.bake import bake
    from bonevat.output import write_bake
    from bonevat.verify import verify

    done = subprocess.run(
        [sys.executable, "-c", EXPORT, str(ASSET_DIR), str(folder), json.dumps(STAGES)],
        check=True,
        capture_output=True,
        text=True,
        timeout=600,
    )
    blender = next(ln.split(" ", 1)[1] for ln in done.stdout.splitlines() if ln.startswith("blender "))
    rows = []
    for name, (file, _options) in STAGES.items():
        src = folder / file
        start = time.perf_counter()
        result = bake(src)
        seconds = time.perf_counter() - start
        out = write_bake(result, folder / f"{name}-bake")
        report = verify(out, reference="usd")
        frames = report.overall("frames")
        mids = report.overall("midpoints")
        rows.append(
            {
                "name": name,
                "file": file,
                "meshes": len(result.character.meshes),
                "rigid": sum(m.rigid for m in result.character.meshes),
                "frames": sum(c.frames for c in report.clips),
                "rate": report.clips[0].rate,
                "usd": report.usd,
                "max": frames["max_rel_error"],
                "p99": frames["p99_rel_error"],
                "mid_max": mids["max_rel_error"],
                "passed": report.passed,
                "seconds": seconds,
                "blender": blender,
            }
        )
    return rows


def section(rows: list[dict]) -> str:
    from pxr import Usd

    lines = [
        SECTION,
        "",
        f"Written by `bench/bench_usd_blender.py`: Blender {rows[0]['blender']}'s "
        "`wm.usd_export` of each repository character, baked with bonevat's defaults and verified with "
        f"midpoints and `--reference usd` (usd-core {'.'.join(map(str, Usd.GetVersion()[1:]))}). Errors are "
        "relative to each mesh's bounding-box diagonal; the budgets are verify's (2e-3 on the largest, "
        "5e-4 on the p99), the reference's tolerance 1e-4.",
        "",
        "| character | stage | meshes (rigid parts) | frames (fps) "
        "| reading vs UsdSkel, max (frames compared) | bake vs reference, max / p99 | midpoints, max "
        "| verify | bake, s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        u = r["usd"]
        lines.append(
            f"| {r['name']} | `{r['file']}` | {r['meshes']} ({r['rigid']}) | {r['frames']} ({r['rate']:g}) "
            f"| {u['max_rel_error']:.1e} ({u['times_compared']} of {u['times']}) "
            f"| {r['max']:.1e} / {r['p99']:.1e} | {r['mid_max']:.1e} | {'PASS' if r['passed'] else 'FAIL'} "
            f"| {r['seconds']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", type=Path, help="write the section into this Markdown document")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bonevat-usd-blender-") as tmp:
        text = section(run(Path(tmp)))
    print(text)
    if args.write:
        write_sections(args.write, text)


if __name__ == "__main__":
    main()
