"""Frame rates per clip: the default bake of this source beside an earlier one's, measured alike.

    python bench/bench_rates.py --json after.json                      # this source
    PYTHONPATH=/path/to/older/src python bench/bench_rates.py --json before.json --generic-pose
    python bench/bench_rates.py --before before.json --after after.json --write docs/frame-rates.md

Every shared asset, the embedded demo creature and two synthetic characters (bench/heldout.py:
the held-out character's size and jittered 37.5/s keys; bench/whip.py: NTSC keys and bursts of
fast rotation) are baked with the default options and measured by ``bonevat verify`` (the whole
chain at the sampled frames and halfway between them). Per clip: frames, rate, how it was chosen,
the verify figures at the midpoints (worst mesh, relative to its diagonal, and relative to the
character's diagonal) and the bytes of its texels; per asset: frames, texture bytes and the
bake's wall time. ``--generic-pose`` poses every rig node by node (for sources whose rigid fast
path is wrong on branching rigs).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from _harness import machine_info, markdown_table, source_state

import bonevat.sample
from bonevat.bake import bake
from bonevat.output import write_bake
from bonevat.tolerances import DEFAULT
from bonevat.verify import DEFAULT_TOLERANCE, P99_SHARE, verify

#: verify's budget (max, p99) of each mesh's diagonal
BUDGET = (DEFAULT_TOLERANCE, DEFAULT_TOLERANCE * P99_SHARE)

ASSETS = Path(__file__).resolve().parents[1] / "tests" / "assets"
NAMES = ["RiggedSimple", "CesiumMan", "Soldier", "RobotExpressive", "demo", "heldout", "whip"]


def _source(name: str, tmp: Path) -> Path:
    if name == "demo":
        from bonevat.demo import creature_glb

        data = creature_glb()
    elif name in ("heldout", "whip"):
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        module = __import__(name)
        data = module.heldout_glb() if name == "heldout" else module.whip_glb()
    else:
        return ASSETS / f"{name}.glb"
    path = tmp / f"{name}.glb"
    path.write_bytes(data)
    return path


def _mid(clip: dict) -> tuple[float, float]:
    m = clip.get("midpoints") or {}
    return m.get("max_rel_error", 0.0), m.get("p99_rel_error", 0.0)


def _scene_mid(report, clip_index: int, scene_diag: float) -> float:
    """The clip's largest midpoint distance (scene units, any mesh) over the character's diagonal."""
    c = report.clips[clip_index]
    worst = max((m.midpoints.max_error for m in c.meshes if m.midpoints), default=0.0)
    return worst / max(scene_diag, 1e-30)


def measure(name: str, tmp: Path) -> dict:
    src = _source(name, tmp)
    t0 = time.perf_counter()
    result = bake(src)
    seconds = time.perf_counter() - t0
    folder = write_bake(result, tmp / name)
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
                "why": c.grid.reason,
                "mid_max": mx,
                "mid_p99": p99,
                "mid_scene": _scene_mid(report, i, result.scene_diagonal),
                "bytes": result.clip_bytes(c),
                "warned": any(
                    w.code == "frame-rate-cap" and f"'{c.name}'" in w.message for w in result.warnings
                ),
            }
        )
    out = {
        "clips": clips,
        "texture_bytes": result.texture_bytes,
        "frames": sum(c.frames for c in result.clips),
        "precision": result.precision,
        "frames_max": d["max_rel_error"],
        "frames_p99": d["p99_rel_error"],
        "bake_s": seconds,
    }
    print(f"{name}: {out['frames']} frames, {result.texture_bytes:,} B, {seconds:.1f} s", flush=True)
    return out


def cap_frames(names: list[str]) -> dict[str, int]:
    """Per asset the frames a 240/s cap on every clip writes (:func:`bonevat.stages.grids.frame_budget`
    of its clips at their key rates)."""
    from bonevat.baked import BakeOptions
    from bonevat.stages.grids import frame_budget, key_rate
    from bonevat.stages.inputs import read_inputs

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            clips = read_inputs([_source(name, Path(tmp))], BakeOptions()).clips
            out[name] = frame_budget(clips, [key_rate(c) for c in clips])
    return out


def _within(c: dict) -> str:
    ok = c["mid_max"] <= BUDGET[0] and c["mid_p99"] <= BUDGET[1]
    return "yes" if ok else "**no**"


def document(before: dict, after: dict) -> str:
    lines = [
        "# Frame rates chosen per clip",
        "",
        "`python bench/bench_rates.py` (see its docstring): every shared asset, the demo creature and two "
        "synthetic characters baked with the default options by the source before this design and by "
        "this one, each bake measured by `bonevat verify`. Within budget means verify's midpoint figures "
        f"(halfway between frames, the whole chain) are within max {BUDGET[0]:.0e} and p99 "
        f"{BUDGET[1]:.0e} of every mesh's diagonal.",
        "",
        "How a clip's frames are chosen now (`bonevat.keyrate`, `bonevat.stages.grids`, "
        "`bonevat.stages.sections`):",
        "",
        "- **Key rates are exact rationals** found from the keys: the largest period on which every key "
        "lies within a thousandth of an interval plus float32 rounding; the simplest rational in the "
        "rates that fit (an integer, else n·1000/1001, else the smallest denominator). 37.5/s is 75/2, "
        "NTSC 29.97 is 30000/1001; `clips[].rate_fraction` holds it, `rate` is its nearest double, and "
        "`duration` is whole key intervals, so `duration × rate` is a whole number of frames.",
        "- **Frames sit on the keys' multiples**: the smallest multiple whose interpolation error halfway "
        f"between frames is within max {DEFAULT.interpolation_rel:.0e} and p99 "
        f"{DEFAULT.interpolation_p99_rel:.1e} (half of verify's budget; the other half is the frames' own "
        "error).",
        "- **Sections**: where the motion needs many frames in a few key intervals only (a punch, a "
        "crack), a clip holds up to 8 runs of whole key intervals, each with its own frames per key, "
        "chosen by dynamic programming from each block's measured share of the budget and measured "
        "again as a whole. The shaders find the run among the clip's constants (the run starts at or "
        "before the time counted in one or two vec4, one table row, one multiply-add; no texel "
        "fetched; docs/shader-stats.md). A bake that extracts root motion keeps even frames.",
        "- **STEP jumps held by a frame pair**: at a key where a STEP channel changes its value (on the "
        "key grid), a run starts one frame after the previous run ends; that frame holds the pose just "
        "before the jump, so no blend crosses it (a clip with more jumps than runs left keeps blending "
        "across them, and those intervals do not choose its frames).",
        "- **Frame budget**: no bake holds more frames than 240/s on every clip would (each clip's frames "
        "at 240/s, or at its key rate where that is faster); a clip may take up to 960/s of what its "
        "neighbours leave.",
        "",
        "## Before",
        "",
        "Run with `--generic-pose` (every rig posed node by node: this source's rigid fast path gives "
        "wrong bone deltas on branching rigs such as the held-out character's once bones × frames "
        "reach 4,096).",
        "",
        *before["machine"],
        f"- source: {before['source']}",
        "",
        "## After",
        "",
        *after["machine"],
        f"- source: {after['source']}",
        "",
        "## Per asset",
        "",
    ]
    head = [
        "asset",
        "bake",
        "frames",
        "240/s cap",
        "texture bytes",
        "precision",
        "bake s",
        "clips over budget",
    ]
    rows = []
    caps = cap_frames([n for n in NAMES if n in after["assets"]])
    for name in [n for n in NAMES if n in after["assets"]]:
        for label, run in (("before", before), ("after", after)):
            c = run["assets"].get(name)
            if c is None:
                continue
            over = [k["name"] for k in c["clips"] if _within(k) != "yes"]
            rows.append(
                [
                    name,
                    label,
                    f"{c['frames']:,}",
                    f"{caps[name]:,}" + ("" if c["frames"] <= caps[name] else " (**over**)"),
                    f"{c['texture_bytes']:,}",
                    c["precision"],
                    f"{c['bake_s']:.1f}",
                    ", ".join(over) or "none",
                ]
            )
    lines += [markdown_table(head, rows, right={2, 3, 4, 6}), ""]
    lines += [
        "240/s cap: the frames a cap of 240/s on every clip writes (each clip's frames at 240/s, or at "
        "its key rate where that is faster: `bonevat.stages.grids.frame_budget`), the texture no bake "
        "may exceed.",
        "",
        "Bake times: one run of `bake()` each (reading included, writing and verify not) on a machine "
        "shared with other work: the rate stage's cost in rough, not a speed claim.",
        "",
        "## Per clip",
        "",
    ]
    head = ["asset", "clip", "bake", "frames", "fps", "mid max", "mid p99", "within", "bytes", "why"]
    rows = []
    for name in [n for n in NAMES if n in after["assets"]]:
        for i, ca in enumerate(after["assets"][name]["clips"]):
            for label, run in (("before", before), ("after", after)):
                a = run["assets"].get(name)
                if a is None:
                    continue
                c = a["clips"][i] if label == "before" else ca
                rows.append(
                    [
                        name,
                        c["name"],
                        label,
                        str(c["frames"]),
                        f"{c['rate']:.6g}",
                        f"{c['mid_max']:.2e}",
                        f"{c['mid_p99']:.2e}",
                        _within(c),
                        f"{c['bytes']:,}",
                        c["why"],
                    ]
                )
    lines += [markdown_table(head, rows, right={3, 4, 5, 6, 8}), ""]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", default=",".join(NAMES))
    ap.add_argument("--json", type=Path, help="measure this source and write its figures here")
    ap.add_argument("--generic-pose", action="store_true")
    ap.add_argument("--before", type=Path)
    ap.add_argument("--after", type=Path)
    ap.add_argument("--write", type=Path)
    args = ap.parse_args()
    if args.json:
        if args.generic_pose:
            bonevat.sample.RIGID_MIN_BONE_FRAMES = 1 << 62
        source, _ = source_state()
        data = {"source": source, "machine": machine_info(), "assets": {}}
        with tempfile.TemporaryDirectory() as tmp:
            for n in args.assets.split(","):  # written after each asset: a long run keeps what it measured
                data["assets"][n] = measure(n, Path(tmp))
                args.json.write_text(json.dumps(data, indent=1))
    if args.before and args.after:
        text = document(json.loads(args.before.read_text()), json.loads(args.after.read_text()))
        print(text)
        if args.write:
            args.write.write_text(text)


if __name__ == "__main__":
    main()
