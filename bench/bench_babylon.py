"""bonevat-babylon against Babylon.js's own baked vertex animation (BakedVertexAnimationManager, its
texture baked in the browser by VertexAnimationBaker from the skinned mesh Babylon's glTF loader
made), same character and clips, in headless Chromium, in one run:

- texture bytes of both (Babylon's at the bake's own frame rates, so both hold the same frames);
- error against the rig at the frames and halfway between them: bonevat's as `bonevat verify
  --json` reports it, Babylon's measured by reading its skinned positions back from the GPU
  (tests/browser/babylon_vat.js) against the rig's own positions (the glTF spec in float64);
- JS CPU ms per frame (median) and draw calls for N instances (bench/browser/babylon_bench.js).

    python bench/bench_babylon.py [--assets CesiumMan,Soldier] [--cpu-assets Soldier] [--counts 1000,5000]
                                  [--draw-counts 100] [--frames 60] [--warmup 10]
                                  [--write docs/benchmarks.md] [--json out.json] [--profile]

The frames of the CPU part go back to back without waiting for the GL (SwiftShader draws WebGL2 on
the CPU in headless Chromium, seconds per frame for thousands of characters): JS CPU ms is the
page's thread, not SwiftShader's drawing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from urllib.parse import quote

import numpy as np
from _docs import write_sections

from bonevat.web import web_dir
from bonevat.web.browser import browser_available, browser_note, run_page
from bonevat.web.server import StaticServer

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from babylon_readback import Rig, babylon_clips, read_babylon  # noqa: E402

SECTION = "## Browser: bonevat-babylon against Babylon's own BakedVertexAnimationManager"


def bake_asset(asset: str, folder: Path) -> Path:
    from bonevat.bake import bake
    from bonevat.output import write_bake

    out = write_bake(bake(ROOT / "tests" / "assets" / f"{asset}.glb"), folder)
    # what loadBake points Babylon's EXR loader at for ZIP decompression (never the network)
    fflate = out / "shaders" / "fflate.js"
    if not fflate.exists():
        shutil.copyfile(ROOT / "node_modules" / "fflate" / "umd" / "index.js", fflate)
    return out


def verify_figures(folder: Path) -> dict:
    """Per mesh: max and p99 relative error at the frames and at the midpoints, as verify says."""
    cmd = [sys.executable, "-m", "bonevat.cli", "verify", str(folder), "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    report = json.loads(proc.stdout)
    out: dict[str, dict] = {}
    for clip in report["clips"]:
        for m in clip["meshes"]:
            f = out.setdefault(m["name"], {"max": 0.0, "p99": 0.0, "mid_max": 0.0, "mid_p99": 0.0})
            f["max"] = max(f["max"], m["max_rel_error"])
            f["p99"] = max(f["p99"], m["p99_rel_error"])
            if m.get("midpoints"):
                f["mid_max"] = max(f["mid_max"], m["midpoints"]["max_rel_error"])
                f["mid_p99"] = max(f["mid_p99"], m["midpoints"]["p99_rel_error"])
    return {"meshes": out, "texture": report_texture(folder)}


def report_texture(folder: Path) -> dict:
    meta = json.loads((folder / "bonevat.json").read_text())
    t = meta["texture"]
    return {"bytes": t["bytes"], "width": t["width"], "height": t["height"], "format": t["format"]}


def babylon_errors(glb: Path, meta: dict, half: bool) -> dict:
    """Babylon's VAT at every frame of every clip (a quarter past it: the manager floors to it) and
    halfway to the next, read back, against the rig at the frame's time and at the halfway time."""
    clips = babylon_clips(meta)
    cases, truth = [], []
    for i, c in enumerate(clips):
        for k in range(c["frames"]):
            cases.append((i, (k + 0.25) / c["rate"] if c["rate"] else 0.0))
            truth.append((i, k / c["rate"] if c["rate"] else 0.0, "frame"))
            if k + 1 < c["frames"]:
                cases.append((i, (k + 0.5) / c["rate"]))
                truth.append((i, (k + 0.5) / c["rate"], "mid"))
    rb = read_babylon(glb, clips, cases, half=half, timeout_s=1500)
    rig = Rig(glb, rb.meshes)
    diag = {m["name"]: m["diagonal"] for m in meta["meshes"]["items"]}
    errors: dict[str, dict[str, list[np.ndarray]]] = {}
    for clip in range(len(clips)):
        idx = [j for j, t in enumerate(truth) if t[0] == clip]
        ref = rig.positions(clip, np.array([truth[j][1] for j in idx]))
        for m, mesh in enumerate(rb.meshes):
            d = diag.get(mesh["name"]) or rig.diagonals()[m]
            for row, j in enumerate(idx):
                e = np.linalg.norm(rb.positions[j][m] - ref[m][row], axis=1) / d
                errors.setdefault(mesh["name"], {}).setdefault(truth[j][2], []).append(e)
    figures = {}
    for name, kinds in errors.items():
        fr, mid = np.concatenate(kinds["frame"]), np.concatenate(kinds.get("mid", [np.zeros(1)]))
        figures[name] = {
            "max": float(fr.max()),
            "p99": float(np.percentile(fr, 99)),
            "mid_max": float(mid.max()),
            "mid_p99": float(np.percentile(mid, 99)),
        }
    noisy = [
        c["text"] for c in rb.console if c["type"] in ("error", "warning") and not browser_note(c["text"])
    ]
    return {
        "meshes": figures,
        "texture": {"bytes": rb.bytes, "width": rb.width, "height": rb.height, "bones": rb.bones},
        "console": noisy,
    }


def cpu_figures(glb: Path, folder: Path, meta: dict, counts: str, frames: int, extra: str = "") -> dict:
    routes = {
        "/": ROOT / "bench" / "browser",
        "/tests/": ROOT / "tests" / "browser",
        "/babylon/": web_dir() / "babylon",
        "/bonevat-babylon/": web_dir() / "bonevat-babylon",
        "/asset/": glb.parent,
        "/bake/": folder,
    }
    clips = quote(json.dumps(babylon_clips(meta)))
    with StaticServer(routes) as server:
        url = f"{server.url}babylon_bench.html?glb=/asset/{glb.name}&bake=/bake/&clips={clips}"
        out = run_page(f"{url}&counts={counts}&frames={frames}{extra}", root=ROOT, timeout_s=3000)
    result = out["result"] or {}
    if out["errors"] or "error" in result:
        raise SystemExit(f"bench_babylon: {out['errors'] or result['error']}")
    result["load"] = os.getloadavg()[0]
    return result


def measure(assets: list[str], counts: str, frames: int, cpu_assets: list[str], extra: str = "") -> dict:
    ok, why = browser_available(ROOT)
    if not ok:
        raise SystemExit(f"bench_babylon: {why}")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for asset in assets:
            folder = bake_asset(asset, Path(tmp) / asset.lower())
            meta = json.loads((folder / "bonevat.json").read_text())
            glb = ROOT / "tests" / "assets" / f"{asset}.glb"
            r = {
                "bonevat": verify_figures(folder),
                "babylon_float": babylon_errors(glb, meta, half=False),
                "babylon_half": babylon_errors(glb, meta, half=True),
                "clips": [
                    {"name": c["name"], "frames": c["frames"], "rate": c["rate"]} for c in meta["clips"]
                ],
                "bones": len(meta["bones"]),
                "precision": meta["precision"],
            }
            if asset in cpu_assets:
                r["cpu"] = cpu_figures(glb, folder, meta, counts, frames, extra)
            results[asset] = r
    return results


def _cpu_args(results: dict, args) -> str:
    timed = [a for a, r in results.items() if "cpu" in r]
    if not timed:
        return "--cpu-assets none "
    draw = f"--draw-counts {args.draw_counts} " if args.draw_counts is not None else ""
    return (
        f"--cpu-assets {','.join(timed)} --counts {args.counts} {draw}--frames {args.frames} "
        f"--warmup {args.warmup} "
    )


def _e(x: float) -> str:
    return f"{x:.1e}"


def _figures(f: dict) -> str:
    return " | ".join(_e(f[k]) for k in ("max", "p99", "mid_max", "mid_p99"))


def document(results: dict, args) -> str:
    renderer = next((r["cpu"]["renderer"] for r in results.values() if "cpu" in r), "SwiftShader")
    lines = [
        SECTION,
        "",
        f"`python bench/bench_babylon.py --assets {args.assets} {_cpu_args(results, args)}"
        f"--write docs/benchmarks.md` in headless Chromium "
        f"({renderer}) on {platform.machine()} with "
        f"{os.cpu_count() or 1} CPU cores (shared with other work while it ran), one run, Babylon.js "
        f"{_babylon_version()}. Each character baked by `bonevat bake` with its defaults (lbs, "
        "precision auto, each clip at its own rate). Babylon's texture is baked in the page by its own "
        "`VertexAnimationBaker.bakeVertexDataSync` from the mesh its glTF loader made, frame k of a clip "
        "at k / rate s with the bake's own rates and frame counts (so both textures hold the same frames); "
        "its sampling loop drives the glTF clip's AnimationGroup (`goToFrame`), since "
        "`scene.beginAnimation(skeleton)` moves animations held by bones, which the glTF loader does not "
        "make.",
        "",
        "Error is relative to each mesh's diagonal, over every vertex at every frame (max, p99) and at "
        "every midpoint between frames. bonevat's figures are `bonevat verify --json`'s (the decoder's "
        "result, which tests/test_browser*.py hold the GPUs to within 1e-5 of the diagonal). Babylon's "
        "are measured: its shader's skinned world positions read back from a float render target "
        "(tests/browser/babylon_vat.js; tests/test_babylon_vat.py holds that readback to the rig within "
        "float32 rounding), against the rig's own positions (the glTF spec in float64, "
        "`bonevat.reference.blender.spec_positions`). Babylon shows frame floor(t · rate) at time t (no "
        "interpolation), so halfway between frames it shows the frame before.",
        "",
        "| character | texture | texels / bone / frame | bytes | max at frames | p99 at frames "
        "| max halfway | p99 halfway |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for asset, r in results.items():
        names = list(r["bonevat"]["meshes"])
        for name in names:
            b = r["bonevat"]["meshes"][name]
            t = r["bonevat"]["texture"]
            label = f"{asset} / {name}" if len(names) > 1 else asset
            lines.append(
                f"| {label} | bonevat {r['precision']} ({t['format']}, {t['width']}×{t['height']}) | 2 | "
                f"{t['bytes']:,} | {_figures(b)} |"
            )
            for kind, fmt in (("babylon_float", "RGBA32F"), ("babylon_half", "RGBA16F")):
                k = r[kind]["meshes"].get(name)
                t = r[kind]["texture"]
                if k is None:
                    continue
                lines.append(
                    f"| {label} | Babylon VAT {kind.split('_')[1]} ({fmt}, {t['width']}×{t['height']}) | 4 | "
                    f"{t['bytes']:,} | {_figures(k)} |"
                )
    lines += [
        "",
        "Babylon's width is (bones + 1) × 4 texels: a 4×4 matrix per bone and one more (the baker stores "
        "`skeleton.getTransformMatrices`, which ends with an identity). bonevat's is 2 texels per bone "
        "(translation + quaternion with a uniform scale) plus one pivot row.",
        "",
    ]
    cpu = [(a, r["cpu"]) for a, r in results.items() if "cpu" in r]
    if cpu:
        lines += [
            "JS CPU ms is the page's own thread per frame: the clock advanced (bonevat: `crowd.time`; "
            f"Babylon: `manager.time`) and `scene.render()`, the median over {args.frames} frames after "
            f"{args.warmup} of warm-up. Every instance plays its own clip and phase (clip i mod the clips "
            "that move, its start spread over the clip), skinned by the GPU every frame on both sides; thin"
            " instances on both (one draw call per mesh part), glTF PBR materials on both, instances on a "
            "grid, every one in view, 640×360. Both contenders are set up, each on its own engine and "
            "canvas, then their frames interleave (frame f of one, then of the other), back to back, "
            "without waiting for the GL, as bench_stadium.py's do: SwiftShader, which draws WebGL2 on the "
            "CPU here, takes seconds per frame for these vertex counts (and compiles each pipeline at its "
            "first draw), so frame ms would be a CPU figure of SwiftShader's, not a GPU's, and are not "
            "reported; the page's thread does not wait for it, and what SwiftShader is still drawing shares"
            " the cores with both contenders alike. Even so, at thousands of characters SwiftShader falls "
            "so far behind that the page waits for Chromium's GPU process at its next call that needs an "
            "answer (the next crowd's setup): a run sending the draws of 1,000 and 5,000 CesiumMan had not "
            "finished after 9 minutes, its page's thread idle (1 s of CPU in 8 minutes) while the GPU "
            "process drew; the previous page, a `readPixels` after every frame, did not finish 1,000 and "
            "5,000 Soldiers in 50 minutes. So at the counts marked *not sent* the context's draw calls are "
            "counted and dropped (the page's thread does all the rest of its frame: culling, uniform and "
            "state updates, the program bound, the instance buffers bound)."
            + _sent_note(cpu)
            + _load_note(cpu)
            + " `performance.now()` steps 0.1 ms in this page (it is not cross-origin isolated), so a "
            "frame's figure is a multiple of 0.1 ms and the medians are of such steps."
            + " Draw calls: Babylon's `SceneInstrumentation` counter, and after the slash "
            "the page's own count of the context's draw calls in `scene.render()`. Setup: page time from a "
            "new engine to the crowd ready (the glTF loaded, bonevat's bake fetched or Babylon's texture "
            "baked in the page, the instances set, the programs compiled, its uploads done).",
            "",
            "| character | N | contender | draws | JS CPU ms (median) | of which clock | min | p25 | p75 "
            "| max | draw calls | setup s |",
            "|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for asset, c in cpu:
            for row in sorted(c["rows"], key=lambda r: r["n"]):
                lines.append(
                    f"| {asset} | {row['n']:,} | {row['contender']} | "
                    f"{'sent' if row.get('draws_sent', True) else 'not sent'} | {row['cpu_ms']:.2f} | "
                    f"{row['advance_ms']:.2f} | {row['cpu_min_ms']:.2f} | {_quartiles(row)} | "
                    f"{row['cpu_max_ms']:.2f} | "
                    f"{row['calls']:.0f} / {row['gl_draws']:.0f} | {row['setup_ms'] / 1000:.1f} |"
                )
        lines += [
            "",
            "Where Babylon's frame differs: it also updates the glTF skeleton, which its VAT shader does "
            "not read but its material needs (the VAT vertex code is sized by NUM_BONE_INFLUENCERS, which "
            "`PrepareDefinesForBones` sets only for a mesh with a skeleton, @babylonjs/core 9.37.1 "
            "Materials/materialHelper.functions.js). Every frame `Skeleton.prepare` (Bones/skeleton.js) "
            "copies each bone's pose from the glTF node it is linked to, which marks the skeleton dirty, "
            "recomputes the bone matrices and uploads them (`RawTexture.update`, a `texImage2D`). "
            "bonevat's parts carry no skeleton (the bake's GLB has the skin in vertex attributes): its "
            "frame sets one uniform per material (`bv_time`) and binds the bone texture.",
            "",
        ]
    else:
        lines += [
            "JS CPU ms per frame and draw calls (`--cpu-assets Soldier --counts 1000,5000`) are not in this "
            "run.",
            "",
        ]
    lines.append(_verdict(results))
    return "\n".join(lines) + "\n"


def _quartiles(row: dict) -> str:
    frames = row.get("cpu_all")
    if not frames:
        return "– | –"
    q = np.percentile(frames, [25, 75])
    return f"{q[0]:.2f} | {q[1]:.2f}"


def _load_note(cpu: list) -> str:
    loads = [c["load"] for _, c in cpu if "load" in c]
    if not loads:
        return ""
    return (
        f" The load average was {max(loads):.1f} on {os.cpu_count() or 1} cores when the CPU part ended "
        "(other work on the machine): a frame's figure includes the time the page's thread waited for "
        "a core, so read the medians, not the maxima."
    )


def _sent_note(cpu: list) -> str:
    sent = sorted({row["n"] for _, c in cpu for row in c["rows"] if row.get("draws_sent", True)})
    if not sent:
        return ""
    return (
        f" At {', '.join(f'{n:,}' for n in sent)} (*sent*) the frames are drawn by SwiftShader, to "
        "compare with the rows that drop them: neither contender uploads or computes anything per "
        "instance in a frame (thin instances, the clock one uniform), so N alone should not move the "
        "page's figure."
    )


def _verdict(results: dict) -> str:
    parts = []
    for asset, r in results.items():
        bv = r["bonevat"]["texture"]["bytes"]
        bf, bh = r["babylon_float"]["texture"]["bytes"], r["babylon_half"]["texture"]["bytes"]
        worst = {k: max(m[k] for m in r["bonevat"]["meshes"].values()) for k in ("max", "mid_max")}
        theirs = {k: max(m[k] for m in r["babylon_float"]["meshes"].values()) for k in ("max", "mid_max")}
        s = (
            f"{asset}: bonevat's texture is {bv / bf:.2f}× the bytes of Babylon's float one and "
            f"{bv / bh:.2f}× "
            f"its half one; at the frames bonevat's largest error is {_ratio(worst['max'], theirs['max'])} "
            f"Babylon's float ({_e(worst['max'])} against {_e(theirs['max'])}); halfway between frames it is "
            f"{_ratio(worst['mid_max'], theirs['mid_max'])} Babylon's ({_e(worst['mid_max'])} against "
            f"{_e(theirs['mid_max'])})"
        )
        if "cpu" in r:
            rows = r["cpu"]["rows"]
            for n in sorted({x["n"] for x in rows}):
                a = next(x for x in rows if x["n"] == n and x["contender"].startswith("bonevat"))
                b = next(x for x in rows if x["n"] == n and not x["contender"].startswith("bonevat"))
                s += (
                    f"; at {n:,} instances bonevat's JS CPU per frame is {a['cpu_ms']:.2f} ms against "
                    f"{b['cpu_ms']:.2f} ms ({a['cpu_ms'] / b['cpu_ms']:.2f}×), {a['calls']:.0f} draw calls "
                    f"against {b['calls']:.0f}"
                )
        parts.append(s + ".")
    return "Against the expectations: " + " ".join(parts)


def _ratio(ours: float, theirs: float) -> str:
    """ "3.0× larger than" / "1/40 of" — which way the figure goes, said."""
    return f"{ours / theirs:.1f}× that of" if ours >= theirs else f"1/{theirs / ours:.0f} of"


def _babylon_version() -> str:
    meta = json.loads((web_dir() / "babylon" / "package.json").read_text())
    return ", ".join(f"{k} {v}" for k, v in meta["bundles"].items())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", default="CesiumMan,Soldier")
    ap.add_argument("--cpu-assets", default=None, help="characters timed for CPU (default: all)")
    ap.add_argument("--counts", default="1000,5000")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=10, help="frames before the timed ones (the JIT warms up)")
    ap.add_argument("--write", type=Path)
    ap.add_argument("--json", type=Path, help="also write the raw figures here")
    ap.add_argument("--from-json", type=Path, help="document the figures of an earlier --json run")
    ap.add_argument(
        "--draw-counts",
        default=None,
        help="the counts whose frames are sent to the GL (default: all; none: no count); at the others "
        "draw calls are counted and not sent, so SwiftShader (on the CPU) draws nothing",
    )
    ap.add_argument(
        "--profile",
        action="store_true",
        help="time every WebGL call of a frame per method (rows' gl_ms, in --json; slows the frame)",
    )
    args = ap.parse_args()
    assets = args.assets.split(",")
    if args.from_json:
        results = json.loads(args.from_json.read_text())
    else:
        cpu_assets = args.cpu_assets.split(",") if args.cpu_assets else assets
        extra = (
            f"&warmup={args.warmup}"
            + ("&profile=1" if args.profile else "")
            + (f"&draw={args.draw_counts.replace('none', '')}" if args.draw_counts is not None else "")
        )
        results = measure(assets, args.counts, args.frames, cpu_assets, extra)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    text = document(results, args)
    print(text)
    if args.write:
        write_sections(args.write, text)


if __name__ == "__main__":
    main()
