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
import bisect
import json
import os
import platform
import sys
import tempfile
import threading
import time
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
            with ThreadClock() as clock:
                out = run_page(url, root=ROOT, timeout_s=3000)
        meta = json.loads((folder / "bonevat.json").read_text())
    _check(out)
    result = out["result"]
    for row in result["rows"]:
        # the page's thread's CPU time over the measured frames, per frame
        split = clock.split_ms(*row["window"])
        for key in ("cpu", "wait", "blocked"):
            row[f"thread_{key}_ms"] = split[key] / row["frames"] if split else None
    result["load"] = os.getloadavg()[0]
    result["lods"] = [lv["requested"] for lv in meta.get("mesh_lods", {}).get("levels", [])]
    return result


class ThreadClock:
    """Samples, every few ms while it is entered, the CPU time (ns, /proc/PID/task/PID/schedstat:
    time on a core, not time waiting for one or blocked) of the main thread of every Chromium
    renderer process descended from this one: the thread a page's JavaScript, three.js and its
    WebGL calls run on, and its run-queue wait. split_ms(t0, t1) splits the wall time between two
    epoch-ms times; the page pauses around its measured frames, so the thread idles at both ends."""

    def __init__(self, period_s: float = 0.005):
        self.period_s = period_s
        self.samples: dict[int, list[tuple[float, int]]] = {}
        self._stop = threading.Event()

    def __enter__(self):
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    @staticmethod
    def _renderers() -> list[int]:
        me, out, parents = os.getpid(), [], {}
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
                parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
                if b"--type=renderer" in Path(f"/proc/{entry}/cmdline").read_bytes():
                    out.append(int(entry))
            except (OSError, ValueError, IndexError):
                continue

        def mine(pid: int) -> bool:
            for _ in range(16):
                pid = parents.get(pid, 0)
                if pid == me:
                    return True
                if pid <= 1:
                    return False
            return False

        return [pid for pid in out if mine(pid)]

    def _run(self) -> None:
        pids: list[int] = []
        last_scan = 0.0
        while not self._stop.is_set():
            now = time.time()
            if now - last_scan > 1.0:
                pids, last_scan = self._renderers(), now
            for pid in pids:
                try:
                    run, wait = Path(f"/proc/{pid}/task/{pid}/schedstat").read_text().split()[:2]
                except (OSError, ValueError):
                    continue
                self.samples.setdefault(pid, []).append((time.time() * 1000, int(run), int(wait)))
            time.sleep(self.period_s)

    def split_ms(self, t0: float, t1: float) -> dict | None:
        """Between two wall-clock times (epoch ms), the busiest renderer main thread's time: on a core
        (cpu), runnable but waiting for one (wait: schedstat's run-queue time), and the rest of the
        wall time (blocked: asleep, e.g. waiting for Chromium's GPU process), in ms."""

        def at(series: list, t: float, field: int) -> float | None:
            k = bisect.bisect_left(series, (t,))
            if k == 0 or k == len(series):
                return None
            a, b = series[k - 1], series[k]
            return a[field] + (b[field] - a[field]) * (t - a[0]) / max(1e-9, b[0] - a[0])

        best = None
        for series in self.samples.values():
            ends = [(at(series, t0, f), at(series, t1, f)) for f in (1, 2)]
            if any(x is None for pair in ends for x in pair):
                continue
            cpu, wait = ((b - a) / 1e6 for a, b in ends)
            if best is None or cpu > best["cpu"]:
                best = {"cpu": cpu, "wait": wait, "blocked": max(0.0, (t1 - t0) - cpu - wait)}
        return best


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
    _shrink(path)
    return out["result"]


def _shrink(path: Path, limit: int = 300 * 1024) -> None:
    """The PNG at ``path`` kept under ``limit`` bytes for the README: as it is when small enough, else
    quantised to 256 colours (Pillow's median cut), else also halved in size."""
    from PIL import Image

    if path.stat().st_size <= limit:
        return
    image = Image.open(path).convert("RGB")
    for scale in (1, 0.75, 0.5):
        size = (round(image.width * scale), round(image.height * scale))
        small = image if scale == 1 else image.resize(size, Image.Resampling.LANCZOS)
        small.quantize(256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
        if path.stat().st_size <= limit:
            return


def _check(out: dict) -> None:
    # GLTFLoader aborts a request three.js's cache answers (the same GLB asked twice): not a failure
    errors = [e for e in out["errors"] if "ERR_ABORTED" not in e]
    if errors or "error" in (out["result"] or {}):
        raise SystemExit(f"bench_stadium: {errors or out['result']['error']}")


def _variant(args) -> tuple[str, str, str]:
    """(heading suffix, the command line's extra options, a sentence) for a run other than the
    default: another canvas size, rasterizer discard, each frame waited for."""
    parts, options = [], []
    if args.viewport != "640x360":
        parts.append(f"a {args.viewport.replace('x', '×')} canvas")
        options.append(f"--viewport {args.viewport}")
    if args.discard:
        parts.append("rasterizer discard")
        options.append("--discard")
    if args.sync:
        parts.append("each frame waited for")
        options.append("--sync")
    if not parts:
        return "", "", ""
    sentence = (
        f"This run: {', '.join(parts)} (the crowd still chooses its LODs for 360 px high, so cells, "
        "buckets and skinned vertices are the default run's"
        + (
            "; after each frame the page reads a pixel back, outside the JS figure, so every frame "
            "starts with Chromium's GPU process idle and no call of it waits for earlier frames"
            if args.sync
            else ""
        )
        + ")."
    )
    return f" ({', '.join(parts)})", " " + " ".join(options), sentence


def document(result: dict, args) -> str:
    levels = ", ".join(f"LOD {lv['level']} {lv['vertices']:,}" for lv in result["levels"])
    sw = result["switch"] or {}
    suffix, options, sentence = _variant(args)
    sync = bool(args.sync)
    lines = [
        SECTION + suffix,
        "",
        f"`python bench/bench_stadium.py --asset {args.asset} --counts {args.counts} --frames {args.frames} "
        f"--base-frames {args.base_frames}{options} --write docs/benchmarks.md` in headless Chromium "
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
        "camera, three.js culls its one InstancedMesh as a whole); the smallest crowd's path is run once "
        "unmeasured before (V8 compiles the code the frames run), and every crowd is built, compiled and "
        "uploaded before the first path. " + sentence,
        "",
        "Page thread CPU ms: the CPU time of the page's thread (the renderer's main thread, where the "
        "page's JavaScript, three.js and the WebGL calls' client side run) over the measured frames, "
        "divided by their count, read by the bench from Linux's /proc schedstat (time on a core: neither "
        "the time the thread waits for a core nor the time it is blocked waiting for Chromium's GPU "
        "process); the page pauses 300 ms before and after the measured frames so that the thread is idle "
        "at both ends. Beside it, per frame, the same thread's time runnable but waiting for a core "
        "(schedstat's run-queue time: the other work on the machine) and the rest of the frames' wall "
        "time, blocked (asleep: waiting for Chromium's GPU process to take commands or data"
        + (", and for each frame to be drawn" if sync else "")
        + "). "
        "JS frame wall ms is the same frames' wall time on that thread (`performance.now()`): "
        "`crowd.update()` "
        "(cells culled and switched, the slot-list entries of the cells that changed bucket moved) and "
        "`renderer.render()`. Slot entries uploaded: the 4-byte entries of the buckets' slot lists sent "
        "to the GL per frame (bufferSubData of the changed ranges; every buffer was created by "
        "`crowd.compile()` before the path). "
        + (
            "Frame ms: the JS frame and then the wait for SwiftShader to finish drawing it (a CPU "
            "figure, SwiftShader's, not a GPU's). "
            if sync
            else "The frames go back to back without waiting for the GL: SwiftShader, which draws WebGL2 "
            "on the CPU here, takes minutes per frame for these vertex counts; Chromium's GPU process draws "
            "behind the page meanwhile, on the same cores, and a call that needs its command or transfer "
            "buffer space waits for it. "
        )
        + "The cores are shared with other work, so a frame's wall time also holds time the page's "
        "thread waited for a core.",
        "",
        "| N | contender | page thread CPU ms / frame (mean) | waiting for a core | blocked | "
        "JS frame wall ms (median) | of which update | JS frame wall ms (max) | draw calls | "
        "skinned vertices / frame | vs LOD 0 | cells drawn | buckets rewritten / frame | "
        "slot entries uploaded / frame |" + (" frame ms, GL waited (median) |" if sync else ""),
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if sync else ""),
    ]
    by_n: dict[int, dict] = {}
    for r in result["rows"]:
        by_n.setdefault(r["n"], {})[r["contender"]] = r
    vertices0 = result["levels"][0]["vertices"]
    for n, pair in sorted(by_n.items()):
        # without LOD-0 frames (--base-frames 0): its skinned vertices, every instance at LOD 0
        base = next((r for name, r in pair.items() if name.startswith("LOD 0")), {"skinned": vertices0 * n})
        for name, r in sorted(pair.items(), key=lambda kv: kv[0].startswith("LOD 0")):
            ratio = f"1/{base['skinned'] / r['skinned']:.0f}" if r is not base and r["skinned"] else "1"
            cells = f"{r['visible_cells']}/{r['cells']}" if "cells" in r else "–"
            rewritten = f"{r['rewritten_per_frame']:.1f}" if "cells" in r else "–"
            entries = f"{r['uploaded_per_frame']:,.0f}" if "cells" in r else "–"
            frame = f" {r['frame_ms']:,.0f} |" if sync else ""
            lines.append(
                f"| {n:,} | {name} | {_ms(r.get('thread_cpu_ms'))} | {_ms(r.get('thread_wait_ms'))} | "
                f"{_ms(r.get('thread_blocked_ms'))} | {r['cpu_ms']:.2f} | "
                f"{r['update_ms']:.2f} | {r['cpu_max_ms']:.2f} | "
                f"{r['calls']:.0f} | {r['skinned']:,.0f} | {ratio} | {cells} | {rewritten} | {entries} |"
                + frame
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
        _verdict(lod, by_n, vertices0, sync),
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
        f"(the load average was {result['load']:.1f} on {os.cpu_count() or 1} cores at the end of the run). "
        "Page thread CPU ms: as in the table above, the wrappers' cost included.",
        "",
        "| N | page thread CPU ms / frame (mean) | JS frame ms | crowd.update() | render(): three.js JS | "
        "render(): WebGL calls | slowest call (its median, frames calling it) |",
        "|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in result["rows"]:
        gl = r["gl_ms"]
        calls = {k: v for k, v in gl.items() if not k.startswith("(")}
        name, top = max(calls.items(), key=lambda kv: kv[1]["ms"] * kv[1]["frames"])
        lines.append(
            f"| {r['n']:,} | {_ms(r.get('thread_cpu_ms'))} | {r['cpu_ms']:.2f} | {r['update_ms']:.2f} | "
            f"{gl['(render outside GL calls)']['ms']:.2f} | {gl['(all GL calls)']['ms']:.2f} | "
            f"{name} {top['ms']:.2f} ({top['frames']}) |"
        )
    return "\n".join(lines) + "\n"


def _verdict(lod: list[dict], by_n: dict, vertices0: int, sync: bool) -> str:
    """The figures against the targets: JS CPU ≤ 1 ms per frame at the largest N and flat over N
    (here: the largest N's figure at most 1.5 times the smallest's, or within 0.2 ms of it), read
    on the page thread's CPU time where the run has it, else on the JS frame's wall time; skinned
    vertices at the largest N ≤ 1/20 of LOD 0's."""
    big = max(lod, key=lambda r: r["n"])
    small = min(lod, key=lambda r: r["n"])
    base = next((r for name, r in by_n[big["n"]].items() if name.startswith("LOD 0")), None)
    ratio = (base["skinned"] if base else vertices0 * big["n"]) / big["skinned"]
    on_cpu = small.get("thread_cpu_ms") is not None and big.get("thread_cpu_ms") is not None
    key = "thread_cpu_ms" if on_cpu else "cpu_ms"
    a, b = small[key], big[key]
    flat = b <= 1.5 * a or b - a <= 0.2
    figure = "the page thread's CPU time per frame" if on_cpu else "the JS frame's wall time (median)"
    idle = ", every frame starting with the GL idle" if sync else ""
    return (
        f"Against the targets, read on {figure}{idle}: {a:.2f} ms at {small['n']:,} and {b:.2f} ms at "
        f"{big['n']:,} (≤ 1 ms at {big['n']:,}: **{'met' if b <= 1 else 'not met'}**; flat from "
        f"{small['n']:,} to {big['n']:,}: **{'met' if flat else 'not met'}**); the JS frame's wall time, "
        f"median, {small['cpu_ms']:.2f} and {big['cpu_ms']:.2f} ms (the path's fastest frame at "
        f"{big['n']:,}: {min(big['cpu_all']):.2f} ms), of which `crowd.update()` {small['update_ms']:.2f} "
        f"and {big['update_ms']:.2f} ms ({small['cells']} and {big['cells']} cells). Skinned vertices at "
        f"{big['n']:,}: 1/{ratio:.1f} of LOD 0's (**{'met' if ratio >= 20 else 'not met'}**: ≤ 1/20)."
    )


def _ms(x: float | None) -> str:
    return "–" if x is None else f"{x:.2f}"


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
    ap.add_argument(
        "--viewport", default="640x360", help="the canvas, WxH (the crowd's LODs are chosen for 360 px high)"
    )
    ap.add_argument(
        "--sync", action="store_true", help="wait for the GL after each frame (outside the JS figure)"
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
        width, height = (int(x) for x in args.viewport.split("x"))
        extra = (
            ("&profile=1" if args.profile else "")
            + ("&discard=1" if args.discard else "")
            + ("&sync=1" if args.sync else "")
            + f"&width={width}&height={height}"
        )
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
