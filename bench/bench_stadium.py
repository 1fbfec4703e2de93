"""The stadium benchmark: N spectators in the viewer's bowl, drawn by bonevat-three's LodCrowd (cells
culled and switched by mesh LOD × influences) against the same crowd at LOD 0 as one InstancedMesh
per primitive, on one camera path in the stands, in headless Chromium, in one run.

    python bench/bench_stadium.py [--asset Soldier] [--counts 10000,50000,100000] [--frames 24]
                                  [--write docs/benchmarks.md] [--screenshot docs/images/stadium.png]

Headless Chromium draws WebGL2 through SwiftShader, on the CPU: frame ms are CPU figures (vertex
and fragment shading included), not a GPU's. JS CPU ms is what the page's thread spends per frame
in crowd.update() and renderer.render(). Until the bake writes mesh LODs (`--lods`), the LOD GLBs
and switch rows come from tests/lod_stand_in.py (meshoptimizer's plain simplify).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
from pathlib import Path

from _docs import write_sections

from bonevat.web import find_three, web_dir
from bonevat.web.browser import browser_available, run_page
from bonevat.web.server import StaticServer

ROOT = Path(__file__).resolve().parents[1]
LODS = (0.5, 0.2, 0.05, 0.02)
SECTION = "## Browser: a stadium — LodCrowd cells and mesh LODs against LOD 0 as one InstancedMesh"


def lod_bake(asset: str, folder: Path, reuse: Path | None = None) -> Path:
    """``asset`` baked with mesh LODs and their measured switch rows into ``folder`` (tests/lod_bake.py),
    or the LOD bake ``reuse`` as it is."""
    if reuse is not None:
        return reuse
    sys.path.insert(0, str(ROOT / "tests"))
    from lod_bake import lod_bake as bake_with_lods

    return bake_with_lods(ROOT / "tests" / "assets" / f"{asset}.glb", folder, fractions=LODS)


def _routes(folder: Path, page_root: Path) -> dict:
    return {
        "/": page_root,
        "/three/": find_three(),
        "/bonevat-three/": web_dir() / "bonevat-three",
        "/view/": web_dir() / "view",
        "/bake/": folder,
    }


def measure(
    asset: str, counts: str, frames: int, base_frames: int, reuse: Path | None = None, extra: str = ""
) -> dict:
    ok, why = browser_available(ROOT)
    if not ok:
        raise SystemExit(f"bench_stadium: {why}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = lod_bake(asset, Path(tmp) / asset.lower(), reuse)
        with StaticServer(_routes(folder, ROOT / "bench" / "browser")) as server:
            url = f"{server.url}stadium.html?counts={counts}&frames={frames}&baseFrames={base_frames}{extra}"
            out = run_page(url, root=ROOT, timeout_s=3000)
        meta = json.loads((folder / "bonevat.json").read_text())
    _check(out)
    result = out["result"]
    result["load"] = os.getloadavg()[0]
    result["lods"] = [lv["requested"] for lv in meta.get("mesh_lods", {}).get("levels", [])]
    return result


def screenshot(
    asset: str, count: int, path: Path, reuse: Path | None = None, timeout_s: float = 1200
) -> dict:
    """The viewer's `--stadium` page after a frame, as a PNG."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = lod_bake(asset, Path(tmp) / asset.lower(), reuse)
        with StaticServer(_routes(folder, web_dir() / "view")) as server:
            path.parent.mkdir(parents=True, exist_ok=True)
            out = run_page(
                f"{server.url}stadium.html?count={count}&frames=1&time=1.3",
                root=ROOT,
                timeout_s=timeout_s,
                screenshot=path,
                size=(1280, 720),
            )
    _check(out)
    return out["result"]


def _check(out: dict) -> None:
    # GLTFLoader aborts a request three.js's cache answers (the same GLB asked twice): not a failure
    errors = [e for e in out["errors"] if "ERR_ABORTED" not in e]
    if errors or "error" in (out["result"] or {}):
        raise SystemExit(f"bench_stadium: {errors or out['result']['error']}")


def document(result: dict, args) -> str:
    levels = ", ".join(f"LOD {lv['level']} {lv['vertices']:,}" for lv in result["levels"])
    sw = result["switch"] or {}
    lines = [
        SECTION,
        "",
        f"`python bench/bench_stadium.py --asset {args.asset} --counts {args.counts} --frames {args.frames} "
        f"--base-frames {args.base_frames} --write docs/benchmarks.md` in headless Chromium "
        f"({result['renderer']}) on {platform.machine()} with {os.cpu_count() or 1} CPU cores (shared with "
        f"other work while it ran), one run. {result['asset']} baked with "
        f"`--lods {','.join(map(str, result.get('lods', LODS)))} --lod-lock soft`, "
        f"vertices per character {levels}; "
        "the switch rows measured as the bake measures them "
        f"(`bonevat.lod.switch`, for {sw.get('resolution')} px, {sw.get('fov_degrees')}°, {sw.get('pixels')} "
        "px), rescaled by the crowd to the bench's 640×360 at 60°. The seats are `bonevat view --stadium`'s "
        f"bowl. The camera path: {args.frames} frames along the top row ({result['path']['row'] + 1}) of the "
        f"{min(_counts(args.counts)):,}-seat bowl, turning along it and looking across the pitch; the larger "
        "bowls add rows outside it, so there the camera sits in the stands. Medians over the path after 2 "
        f"frames of warm-up (the LOD-0 crowd: {args.base_frames} frames; its figures do not depend on the "
        "camera, three.js culls its one InstancedMesh as a whole).",
        "",
        "JS CPU ms is the page's own thread per frame: `crowd.update()` (cells culled and switched, slot "
        "lists of the buckets that changed rewritten) and `renderer.render()`. The frames go back to back "
        "without waiting for the GL: SwiftShader, which draws WebGL2 on the CPU here, takes minutes per "
        "frame for these vertex counts (the frame ms of such a run would be a CPU figure, not a GPU's, and "
        "is not reported). Chromium's GPU process draws behind the page meanwhile, on the same 2 cores, "
        "and a buffer upload can wait for it: the render part of the LodCrowd's JS figure includes that "
        "wait, which a GPU that keeps up does not impose; the update part is pure JavaScript.",
        "",
        "| N | contender | JS CPU ms (median) | of which update | JS CPU ms (max) | draw calls | "
        "skinned vertices / frame | vs LOD 0 | cells drawn | buckets rewritten / frame |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    by_n: dict[int, dict] = {}
    for r in result["rows"]:
        by_n.setdefault(r["n"], {})[r["contender"]] = r
    for n, pair in sorted(by_n.items()):
        base = next(r for name, r in pair.items() if name.startswith("LOD 0"))
        for name, r in sorted(pair.items(), key=lambda kv: kv[0].startswith("LOD 0")):
            ratio = f"1/{base['skinned'] / r['skinned']:.0f}" if r is not base and r["skinned"] else "1"
            cells = f"{r['visible_cells']}/{r['cells']}" if "cells" in r else "–"
            rewritten = f"{r['rewritten_per_frame']:.1f}" if "cells" in r else "–"
            lines.append(
                f"| {n:,} | {name} | {r['cpu_ms']:.2f} | {r['update_ms']:.2f} | {r['cpu_max_ms']:.2f} | "
                f"{r['calls']:.0f} | {r['skinned']:,.0f} | {ratio} | {cells} | {rewritten} |"
            )
    lod = [r for r in result["rows"] if "cells" in r]
    lines += [
        "",
        "Instances per bucket on the path's last frame: "
        + "; ".join(
            f"{r['n']:,}: " + ", ".join(_bucket(b) for b in r["buckets"] if b["instances"]) for r in lod
        )
        + ".",
        "",
        _verdict(lod, by_n),
    ]
    return "\n".join(lines) + "\n"


def document_profile(result: dict, args) -> str:
    """The --profile section: per N, the JS frame's median and its parts (crowd.update(); inside
    render(), three.js's own JavaScript and the WebGL calls, each call timed by a wrapper)."""
    drawing = "rasterizer discard (the same calls, nothing drawn)" if args.discard else "SwiftShader drawing"
    lines = [
        f"## Browser: where the stadium's JS frame goes ({drawing})",
        "",
        f"`python bench/bench_stadium.py --counts {args.counts} --frames {args.frames} --base-frames 0 "
        f"--profile{' --discard' if args.discard else ''} --write docs/benchmarks.md`, the LodCrowd path "
        f"of the table above, one run, in headless Chromium ({result['renderer']}) on "
        f"{os.cpu_count() or 1} CPU cores shared with other work. Every method of the WebGL context is "
        "wrapped and timed (the wrappers add their own cost: these frames are not the table's). Medians "
        "per frame over the path after 2 frames of warm-up; the parts' medians need not add up to the "
        "frame's: a frame is also slow outside the timed parts when the page's thread waits for a core "
        f"(the load average was {result['load']:.1f} on {os.cpu_count() or 1} cores at the end of the run).",
        "",
        "| N | JS frame ms | crowd.update() | render(): three.js JS | render(): WebGL calls | "
        "slowest call (its median, frames calling it) |",
        "|---:|---:|---:|---:|---:|---|",
    ]
    for r in result["rows"]:
        gl = r["gl_ms"]
        calls = {k: v for k, v in gl.items() if not k.startswith("(")}
        name, top = max(calls.items(), key=lambda kv: kv[1]["ms"] * kv[1]["frames"])
        lines.append(
            f"| {r['n']:,} | {r['cpu_ms']:.2f} | {r['update_ms']:.2f} | "
            f"{gl['(render outside GL calls)']['ms']:.2f} | {gl['(all GL calls)']['ms']:.2f} | "
            f"{name} {top['ms']:.2f} ({top['frames']}) |"
        )
    return "\n".join(lines) + "\n"


def _verdict(lod: list[dict], by_n: dict) -> str:
    """The figures against the targets: JS CPU ≤ 1 ms median at the largest N and flat over N; skinned
    vertices at the largest N ≤ 1/20 of LOD 0's."""
    big = max(lod, key=lambda r: r["n"])
    small = min(lod, key=lambda r: r["n"])
    base = next(r for name, r in by_n[big["n"]].items() if name.startswith("LOD 0"))
    ratio = base["skinned"] / big["skinned"]
    return (
        f"Against the targets: `crowd.update()` takes {small['update_ms']:.2f} ms at {small['n']:,} and "
        f"{big['update_ms']:.2f} ms at {big['n']:,} "
        f"({'met' if big['update_ms'] <= 1 else 'not met'}: ≤ 1 ms, "
        f"flat from {small['cells']} to {big['cells']} cells); the whole JS frame, "
        f"{small['cpu_ms']:.1f} and {big['cpu_ms']:.1f} ms, is "
        f"{'within' if big['cpu_ms'] <= 1 else 'over'} 1 ms here, its render part waiting on SwiftShader "
        f"(the path's fastest frame: {min(big['cpu_all']):.1f} ms). Skinned vertices at "
        f"{big['n']:,}: 1/{ratio:.1f} of LOD 0's ({'met' if ratio >= 20 else 'not met'}: ≤ 1/20)."
    )


def _bucket(b: dict) -> str:
    return f"LOD {b['level']}×{b['influences']} {b['instances']:,}"


def _counts(text: str) -> list[int]:
    return [int(x) for x in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--asset", default="Soldier")
    ap.add_argument("--counts", default="10000,50000,100000")
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--base-frames", type=int, default=3)
    ap.add_argument("--write", type=Path)
    ap.add_argument("--json", type=Path, help="also write the raw figures here")
    ap.add_argument("--from-json", type=Path, help="document the figures of an earlier --json run")
    ap.add_argument(
        "--screenshot", type=Path, help="write the viewer's --stadium page as a PNG here, then stop"
    )
    ap.add_argument("--screenshot-count", type=int, default=100000)
    ap.add_argument(
        "--screenshot-timeout", type=float, default=3600, help="seconds the one frame may take (SwiftShader)"
    )
    ap.add_argument("--bake", type=Path, help="a LOD bake folder to use as it is (default: bake the asset)")
    ap.add_argument("--keep", type=Path, help="copy the LOD bake here for a later --bake")
    ap.add_argument(
        "--profile",
        action="store_true",
        help="time every WebGL call of render() per method (rows' gl_ms; slows the frame: not for the table)",
    )
    ap.add_argument(
        "--discard", action="store_true", help="GL_RASTERIZER_DISCARD: the same calls, nothing drawn"
    )
    args = ap.parse_args()
    if args.keep and not args.bake:
        args.bake = lod_bake(args.asset, args.keep)
    if args.screenshot:
        print(
            json.dumps(
                screenshot(
                    args.asset, args.screenshot_count, args.screenshot, args.bake, args.screenshot_timeout
                )
            )
        )
        return
    if args.from_json:
        result = json.loads(args.from_json.read_text())
    else:
        extra = ("&profile=1" if args.profile else "") + ("&discard=1" if args.discard else "")
        result = measure(args.asset, args.counts, args.frames, args.base_frames, args.bake, extra)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    if args.profile:  # the split of the JS frame, not the table (the wrappers cost time themselves)
        text = document_profile(result, args)
        print(text)
        if args.write:
            write_sections(args.write, text)
        return
    text = document(result, args)
    print(text)
    if args.write:
        write_sections(args.write, text)


if __name__ == "__main__":
    main()
