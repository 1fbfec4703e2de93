"""The browser benchmark: N characters as a bonevat crowd (bonevat-three's InstancedMesh) against N
three.js SkinnedMesh clones with their own AnimationMixers, in headless Chromium, in one run.

    python bench/bench_browser.py [--asset CesiumMan] [--counts 100,1000,5000] [--frames 8]
                                  [--write docs/benchmarks.md]

Headless Chromium here draws WebGL2 through SwiftShader, on the CPU: its frame times are CPU
figures (shader cost included), not a GPU's. The CPU ms column is what the page's own thread spends
per frame (animation update and renderer.render()), the part a real GPU would not take away.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
from pathlib import Path

from _docs import write_sections

from bonevat.bake import bake
from bonevat.output import write_bake
from bonevat.web import find_three, web_dir
from bonevat.web.browser import browser_available, run_page
from bonevat.web.server import StaticServer

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## Browser: bonevat-three crowd against three.js SkinnedMesh"


def measure(asset: str, counts: str, frames: int) -> dict:
    ok, why = browser_available(ROOT)
    if not ok:
        raise SystemExit(f"bench_browser: {why}")
    source = ROOT / "tests" / "assets" / f"{asset}.glb"
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_bake(bake(source), Path(tmp) / asset.lower())
        routes = {
            "/": ROOT / "bench" / "browser",
            "/three/": find_three(ROOT),
            "/bonevat-three/": web_dir() / "bonevat-three",
            "/bake/": folder,
            "/source/": source.parent,
        }
        with StaticServer(routes) as server:
            out = run_page(f"{server.url}?counts={counts}&frames={frames}", root=ROOT, timeout_s=3000)
    if out["errors"] and not all("ERR_ABORTED" in e for e in out["errors"]):
        raise SystemExit(f"bench_browser: {out['errors']}")
    result = out["result"]
    if "error" in result:
        raise SystemExit(f"bench_browser: {result['error']}")
    return result


def document(result: dict, args) -> str:
    lines = [
        SECTION,
        "",
        f"`python bench/bench_browser.py --asset {args.asset} --counts {args.counts} "
        f"--frames {args.frames} --write docs/benchmarks.md` in headless Chromium ({result['renderer']}) "
        f"on {platform.machine()} with {_cpus()} CPU cores; {result['asset']}, mode {result['mode']}, "
        f"640×360, no shadows; medians of {args.frames} frames after 1 of warm-up. "
        "**SwiftShader rasterises on the CPU: these are CPU figures**, shader work included — on a "
        "real GPU the frame time of both contenders falls, the CPU ms of the skeletal clones (one "
        "AnimationMixer, skeleton update and bone-texture upload per character) does not.",
        "",
        "| N | contender | CPU ms / frame | frame ms | draw calls | frame ms vs SkinnedMesh |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    by_n: dict[int, dict] = {}
    for r in result["rows"]:
        by_n.setdefault(r["n"], {})[r["contender"]] = r
    for n, pair in by_n.items():
        skel = pair.get("three.js SkinnedMesh clones")
        for name, r in pair.items():
            ratio = f"{r['frame_ms'] / skel['frame_ms']:.2f}" if skel else "–"
            lines.append(
                f"| {n:,} | {name} | {r['cpu_ms']:.2f} | {r['frame_ms']:.1f} | {r['calls']:,} | {ratio} |"
            )
    return "\n".join(lines) + "\n"


def _cpus() -> int:
    import os

    return os.cpu_count() or 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--asset", default="CesiumMan")
    ap.add_argument("--counts", default="100,1000,5000")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--write", type=Path)
    args = ap.parse_args()
    text = document(measure(args.asset, args.counts, args.frames), args)
    print(text)
    if args.write:
        write_sections(args.write, text)


if __name__ == "__main__":
    main()
