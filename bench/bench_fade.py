"""The browser cross-fade benchmark: a bonevat-three crowd with a tenth of its instances mid-fade,
no fade against mesh-space fades (bv_skin_blend) against joint-space fades (the pose pass, then
bv_skin_pose), side by side in one headless-Chromium run.

    python bench/bench_fade.py [--asset Soldier] [--count 1000] [--fading 0.1] [--frames 8]
                               [--from Walk --to Run] [--write docs/benchmarks.md]

Headless Chromium here draws WebGL2 through SwiftShader, on the CPU: frame and pass times are CPU
figures (shader work included), not a GPU's; CPU ms is what the page's thread spends per frame.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
from pathlib import Path

from _docs import write_sections

from bonevat.bake import bake
from bonevat.decode import joint_skeleton
from bonevat.output import write_bake
from bonevat.web import find_three, web_dir
from bonevat.web.browser import browser_available, run_page
from bonevat.web.server import StaticServer

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## Browser: cross-fades in joint space, mesh space and none (bonevat-three)"


def measure(args) -> dict:
    ok, why = browser_available(ROOT)
    if not ok:
        raise SystemExit(f"bench_fade: {why}")
    source = ROOT / "tests" / "assets" / f"{args.asset}.glb"
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_bake(bake(source), Path(tmp) / args.asset.lower())
        import json

        meta = json.loads((folder / "bonevat.json").read_text())
        depth = joint_skeleton(meta).depth
        routes = {
            "/": ROOT / "bench" / "browser",
            "/three/": find_three(),
            "/bonevat-three/": web_dir() / "bonevat-three",
            "/bake/": folder,
        }
        query = f"count={args.count}&fading={args.fading}&frames={args.frames}"
        if args.clip_from:
            query += f"&from={args.clip_from}&to={args.clip_to}"
        with StaticServer(routes) as server:
            out = run_page(f"{server.url}fade.html?{query}", root=ROOT, timeout_s=3000)
    if out["errors"] and not all("ERR_ABORTED" in e for e in out["errors"]):
        raise SystemExit(f"bench_fade: {out['errors']}")
    result = out["result"]
    if "error" in result:
        raise SystemExit(f"bench_fade: {result['error']}")
    result["levels"] = int((depth + 1).sum())
    result["max_depth"] = int(depth.max())
    return result


def document(result: dict, args) -> str:
    clips = f" --from {args.clip_from} --to {args.clip_to}" if args.clip_from else ""
    rows = {r["space"]: r for r in result["rows"]}
    none = rows["plain"]
    lines = [
        SECTION,
        "",
        f"`python bench/bench_fade.py --asset {args.asset} --count {args.count} --fading {args.fading} "
        f"--frames {args.frames}{clips} --write docs/benchmarks.md` in headless Chromium "
        f"({result['renderer']}) on {platform.machine()} with {os.cpu_count()} CPU cores (shared); "
        f"{result['asset']} ({result['vertices']:,} vertices, {result['bones']} bones, depth "
        f"{result['max_depth']}), mode {result['mode']}, {result['count']:,} instances playing "
        f"{result['from']}, {rows['joint']['fading']} of them fading into {result['to']} (w near ½); "
        f"640×360, no shadows; medians of {args.frames} frames after 1 of warm-up. **SwiftShader "
        "rasterises on the CPU: frame and pass ms are CPU figures**, shader work included, not a GPU's. "
        "CPU ms: the page's thread per frame (crowd.update and renderer.render); pass ms: crowd.update "
        "then gl.finish (the pose pass drawn and finished: 0 without joint-space fades); frame ms: the "
        "whole frame, finished.",
        "",
        "| fades | instances fading | CPU ms / frame | pass ms | frame ms | frame ms vs no fade |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    label = {
        "plain": "none, `loadBake(url, { fades: false })` (bv_skin alone)",
        "none": "none (the default shader: bv_skin beside both fade paths)",
        "mesh": "mesh space (bv_skin_blend)",
        "joint": "joint space (pose pass)",
    }
    for space in ("plain", "none", "mesh", "joint"):
        r = rows[space]
        ratio = r["frame_ms"] / none["frame_ms"]
        lines.append(
            f"| {label[space]} | {r['fading']:,} | {r['cpu_ms']:.2f} | {r['pass_ms']:.2f} | "
            f"{r['frame_ms']:.1f} | {ratio:.2f} |"
        )
    lines += [
        "",
        f"The pass draws {result['bones']} bones × {2 if result['mode'] != 'matrix' else 3} texels per "
        f"fading instance; each texel walks its bone's ancestors ({result['levels']} levels over the "
        "skeleton, bones × (depth + 1) summed), decoding both clips' deltas (2 frames each) at every "
        "level. The fading instances' vertex shaders then fetch 2 texels per influence from the pose row "
        "instead of 2 × 2 × 2 from the bone texture (mesh space).",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--asset", default="Soldier")
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--fading", type=float, default=0.1)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--from", dest="clip_from", default="Walk")
    ap.add_argument("--to", dest="clip_to", default="Run")
    ap.add_argument("--write", type=Path)
    args = ap.parse_args()
    text = document(measure(args), args)
    print(text)
    if args.write:
        write_sections(args.write, text)


if __name__ == "__main__":
    main()
