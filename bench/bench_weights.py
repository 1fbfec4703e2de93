"""8-bit weights rounded for positions: what the chooser costs the bake, and what rounding can reach.

Run from the repository root::

    python bench/bench_weights.py                               # prints the Markdown section
    python bench/bench_weights.py --write docs/accuracy.md      # ... and writes it into the document
    python bench/bench_weights.py --quick                       # one round, two assets

Two parts:

- **Time.** ``--worker time REPEAT ASSET...`` bakes each asset with the defaults, samples its
  clips on the grids that bake chose, and times ``choose_roundings`` over every primitive for
  those poses (with the grid of w0 the asset's layout gives, where the source has one), largest-
  remainder rounding alone, and the whole ``bake()``: medians of REPEAT runs inside the worker. The
  workers run in child processes importing either the baseline commit's ``src/`` (``--against``,
  default :data:`_baseline.DEFAULT_BASELINE`) or the working tree's, interleaved round by round
  (``bench/_baseline.py``); the document quotes ratios of the medians.
- **Accuracy** (working tree only). Per mesh and clip, the weights' own error (the float64 skin
  with the decoded weights against the one with the exact weights, the rest of the chain exact),
  relative to the mesh's rest-pose diagonal as verify measures it: largest remainder, the chooser on
  the 8-bit grid alone (what bakes stored before w0's low bits), the chooser with w0 on the layout's
  grid (compact7: 1/1020, what the bake stores), and a wider integer search on the 8-bit grid
  (every count within ``WIDE`` steps of the exact weight, the one-step bound relaxed; w3 ≥ 0 and
  the counts non-increasing kept). For the meshes whose vertices all have two influences, the
  nearest rounding of their one free weight on a grid of 1/510 and 1/1020 and the best that an
  extra influence on any other bone reaches on the 8-bit grid.
- **Verify.** ``--worker verify``: ``bonevat verify``'s figures and error sources for Soldier's
  default bake, once with each source (before / now side by side).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _docs import write_sections

REPO = Path(__file__).resolve().parents[1]
ASSET_DIR = REPO / "tests" / "assets"
ASSETS = ("RiggedSimple", "CesiumMan", "Soldier", "RobotExpressive")
SECTION = "## 8-bit weights rounded for positions"
#: the rate of a one-frame clip's grid (any rate gives its one frame)
ONE_FRAME_FPS = 30.0
#: the wider search's reach around the exact count (steps), and an extra bone's largest count
WIDE = 2
EXTRA_COUNTS = 3
#: the column of what the bake stores: the chooser with w0 on its layout's grid
CHOSEN = "chosen, w0 on 1/1020 (now)"


def _poses(character, result) -> list[np.ndarray]:
    """Each baked clip's sampled deltas, on the grid the default bake ``result`` chose for it."""
    from bonevat.sample import frame_grid, sample_deltas

    by_name = {c.name: c for c in character.scene.clips}
    out = []
    for baked in result.clips:
        clip = by_name[baked.name]
        grid = frame_grid(clip, baked.rate if baked.rate > 0 else ONE_FRAME_FPS)
        assert grid.count == baked.frames, (baked.name, grid.count, baked.frames)
        out.append(sample_deltas(character, clip, grid.times))
    return out


def _median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def worker_time(assets: list[str], repeat: int) -> dict:
    """Seconds (medians): choose_roundings and quantize_weights over every primitive, and bake()."""
    from bonevat.bake import bake
    from bonevat.combine import combine
    from bonevat.encode.layout import influence_layout_for
    from bonevat.encode.optweights import choose_roundings
    from bonevat.encode.skin import quantize_weights, strongest_influences

    out = {}
    for name in assets:
        src = ASSET_DIR / f"{name}.glb"
        character = combine([src])
        deltas = np.concatenate(_poses(character, bake(src)))
        # what the bake passes: w0's grid where the source's layout has low bits of w0
        steps = getattr(influence_layout_for(character.skeleton.count), "w0_steps", 1)
        grid = {"steps": steps} if steps > 1 else {}
        prims = []
        for mesh in character.meshes:
            for bp in mesh.primitives:
                b, w, _ = strongest_influences(bp.bones, bp.weights)
                prims.append((bp.positions, b, w))

        def chooser(prims=prims, deltas=deltas, grid=grid):
            for p, b, w in prims:
                choose_roundings(p, b, w, deltas, **grid)

        def largest(prims=prims):
            for _, _, w in prims:
                quantize_weights(w)

        out[f"{name}.choose_s"] = _median_time(chooser, repeat)
        out[f"{name}.largest_s"] = _median_time(largest, repeat)
        out[f"{name}.bake_s"] = _median_time(lambda src=src: bake(src), repeat)
        out[f"{name}.frames"] = len(deltas)
        out[f"{name}.vertices"] = sum(len(p) for p, _, _ in prims)
    return out


# --------------------------------------------------------------------------------------------
# Accuracy (the working tree's bonevat)


def _frame_errors(x, bones, exact, decoded, deltas) -> np.ndarray:
    """(F, V) distance of the float64 skin with ``decoded`` weights from the one with ``exact``."""
    pts = np.einsum("fvkij,vj->fvki", deltas[:, :, :3, :][:, bones], x, optimize=True)
    return np.linalg.norm(np.einsum("vk,fvki->fvi", decoded - exact, pts), axis=-1)


def _wide_counts(x, bones, w, deltas) -> np.ndarray:
    """Per vertex, the counts within WIDE steps of 255·w (w3 = 255 − Σ ≥ 0, counts non-increasing,
    an unused slot kept at 0) with the least worst error over ``deltas``; the chooser's on ties."""
    from bonevat.encode.optweights import choose_roundings, rounding_errors

    offs = np.array(list(itertools.product(range(-WIDE, WIDE + 2), repeat=3)))
    base = np.floor(255.0 * w[:, :3]).astype(np.int64)
    cand = base[:, None, :] + offs[None]
    cand = np.concatenate([cand, 255 - cand.sum(axis=2, keepdims=True)], axis=2)
    chosen = choose_roundings(x[:, :3], bones, w, deltas)[0].astype(np.int64)
    chosen[:, 3] = 255 - chosen[:, :3].sum(axis=1)
    cand = np.concatenate([chosen[:, None], cand], axis=1)
    ok = np.all(cand >= 0, axis=2) & np.all(np.diff(cand, axis=2) <= 0, axis=2)
    ok &= np.all((w[:, None, :] > 0) | (cand == 0), axis=2)
    ok &= np.all(np.abs(cand - 255.0 * w[:, None, :]) < WIDE + 1, axis=2)
    out = chosen.copy()
    for v0 in range(0, len(w), 2048):  # the error of 125 candidates a vertex, a slice of vertices at a time
        s = slice(v0, v0 + 2048)
        err = rounding_errors(x[s, :3], bones[s], w[s], cand[s], deltas)
        err[~ok[s]] = np.inf
        out[s] = np.take_along_axis(cand[s], err.argmin(axis=1)[:, None, None], axis=1)[:, 0]
    return out


def _extra_bone(x, bones, w, deltas, bone_count) -> np.ndarray:
    """Two-influence vertices: (V,) the least worst error over ``deltas`` of 8-bit counts that add
    up to EXTRA_COUNTS of one more bone (any other of the skeleton) to the two, the first count
    anywhere within 3 steps; the nearest rounding of the two alone included (no extra count)."""
    pts = np.einsum("fbij,vj->vfbi", deltas[:, :, :3, :], x)  # (V, F, B, 3)
    v = np.arange(len(w))
    a, b = pts[v, :, bones[:, 0]], pts[v, :, bones[:, 1]]  # (V, F, 3)
    target = w[:, 0, None, None] * a + w[:, 1, None, None] * b
    near = np.round(255.0 * w[:, 0]).astype(np.int64)
    best = np.full(len(w), np.inf)
    for k in range(bone_count):
        other = (bones[:, 0] != k) & (bones[:, 1] != k)
        c = pts[:, :, k]
        for n2 in range(EXTRA_COUNTS + 1):
            for d0 in range(-3, 4):
                n0 = near + d0
                n1 = 255 - n0 - n2
                ok = (n0 >= n1) & (n1 >= n2) & (other | (n2 == 0))
                skin = (n0[:, None, None] * a + n1[:, None, None] * b + n2 * c) / 255.0
                e = np.linalg.norm(skin - target, axis=-1).max(axis=1)
                best = np.where(ok, np.minimum(best, e), best)
    return best


def _decoded(stored: np.ndarray, low: np.ndarray, steps: int) -> np.ndarray:
    """Stored UNORM8 counts and w0's low bits → (V, 4) float64 weights as the decoder reads them:
    w0 = (steps·r + e) / T, w1 = (steps·g − e) / T, w2 = b / 255, w3 = 1 − Σ (T = 255·steps)."""
    q = steps * stored[:, :3].astype(np.int64)
    q[:, 0] += low
    q[:, 1] -= low
    w = q / (255.0 * steps)
    return np.concatenate([w, 1.0 - w.sum(axis=1, keepdims=True)], axis=1)


def accuracy(assets: list[str]) -> list[dict]:
    """One row per asset, mesh and clip: max and p99 of each rounding's error, relative."""
    from bonevat.accuracy import VertexSet, diagonals
    from bonevat.bake import bake
    from bonevat.combine import combine
    from bonevat.encode.layout import influence_layout_for
    from bonevat.encode.optweights import choose_roundings
    from bonevat.encode.skin import quantize_weights, strongest_influences
    from bonevat.sample import rest_deltas

    rows = []
    for name in assets:
        character = combine([ASSET_DIR / f"{name}.glb"])
        steps = influence_layout_for(character.skeleton.count).w0_steps
        clips = _poses(character, bake(ASSET_DIR / f"{name}.glb"))
        deltas = np.concatenate(clips)
        rest = rest_deltas(character)
        for mesh in character.meshes:
            if mesh.rigid:
                continue
            parts = [strongest_influences(bp.bones, bp.weights)[:2] for bp in mesh.primitives]
            pos = np.concatenate([bp.positions for bp in mesh.primitives])
            b = np.concatenate([p[0] for p in parts])
            w = np.concatenate([p[1] for p in parts])
            diag = float(diagonals(VertexSet(pos, b, w, np.zeros(len(pos), int)), rest, 1)[0])
            x = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
            t = time.perf_counter()
            lr = quantize_weights(w)
            decoded = {
                "largest remainder": _decoded(lr, np.zeros(len(w), np.int64), 1),
                "chosen, 8-bit w0 (before)": _decoded(*choose_roundings(pos, b, w, deltas), 1),
                CHOSEN: _decoded(*choose_roundings(pos, b, w, deltas, steps=steps), steps),
            }
            decoded[f"within {WIDE} steps"] = _wide_counts(x, b, w, deltas) / 255.0
            two = bool(np.all(np.sum(w > 0, axis=1) == 2))
            if two:  # one free weight: the nearest on a finer grid is the best at every frame
                for top in (510, 1020):
                    w0 = np.round(top * w[:, 0]) / top
                    decoded[f"w0 on 1/{top}"] = np.stack([w0, 1.0 - w0, 0 * w0, 0 * w0], axis=1)
                extra = _extra_bone(x, b, w, deltas, character.skeleton.count) / diag
                chosen_worst = np.max(
                    [
                        _frame_errors(x, b, w, decoded["chosen, 8-bit w0 (before)"], c).max(axis=0)
                        for c in clips
                    ],
                    axis=0,
                )
            for clip, d in zip(character.scene.clips, clips, strict=True):
                row = {"asset": name, "mesh": mesh.name, "clip": clip.name, "vertices": len(pos)}
                for label, q in decoded.items():
                    e = _frame_errors(x, b, w, q, d) / diag
                    row[label] = (float(e.max()), float(np.percentile(e, 99)))
                rows.append(row)
            if two:
                rows[-1]["extra"] = {
                    "median worst": float(np.median(extra)),
                    "median worst, chosen": float(np.median(chosen_worst / diag)),
                    "max worst": float(extra.max()),
                    "max worst, chosen": float(chosen_worst.max() / diag),
                }
            print(f"{name} / {mesh.name}: {time.perf_counter() - t:.1f} s", file=sys.stderr)
    return rows


def verify_sources() -> list[dict]:
    """Soldier's default bake measured by verify (the importing source's bonevat): per clip and
    mesh, max, p99 and each error source's largest step."""
    from bonevat.bake import bake
    from bonevat.output import write_bake
    from bonevat.verify import SOURCES, verify

    with tempfile.TemporaryDirectory() as tmp:
        report = verify(write_bake(bake(ASSET_DIR / "Soldier.glb"), Path(tmp) / "s"), midpoints=False)
    out = []
    for clip in report.clips:
        for m in clip.meshes:
            out.append(
                {
                    "clip": clip.name,
                    "mesh": m.name,
                    "max": m.frames.max_rel_error,
                    "p99": m.frames.p99_rel_error,
                    **{s: m.frames.sources[s] for s in SOURCES},
                }
            )
    return out


# --------------------------------------------------------------------------------------------
# The document


def _pair(v: tuple[float, float]) -> str:
    return f"{v[0]:.2e} / {v[1]:.2e}"


def document(timing: dict, accuracy_rows: list[dict], sources: dict[str, list[dict]], command: str) -> str:
    from _harness import machine_info, markdown_table

    from bonevat.verify import SOURCES

    labels, runs = timing["labels"], timing["medians"]
    before, now = labels
    lines = [
        SECTION,
        "",
        f"`{command}`. Bake time: each asset's clips sampled on the default bake's grids, medians of "
        f"{timing['repeat']} runs inside each of {timing['rounds']} rounds, the two sources' workers "
        f"interleaved (`bench/_baseline.py`); **{before}** is the commit before this change, **{now}** "
        "the working tree. Before, the chooser searched the 8-bit grid; now, in the compact7 layout "
        "(every asset here), w0 has two more bits (bit 7 of the alpha byte and bit 10 of TEXCOORD_1.x, "
        "which the indices leave unused; they move e / 1020 from w1 to w0) and the chooser searches w0's "
        "grid of 1/1020 jointly with w2 and w3 rounded down or up (tests/test_optweights.py holds its "
        "choices to the exact skins).",
        "",
    ]
    head = ["asset", "vertices", "frames", "chooser before s", "chooser now s", "now / before"]
    head += ["largest remainder s", "bake() now s", "chooser share of bake()", "bake() now / before"]
    rows = []
    for name in timing["assets"]:
        b, n = runs[before], runs[now]
        rows.append(
            [
                name,
                f"{int(n[f'{name}.vertices']):,}",
                f"{int(n[f'{name}.frames'])}"
                if b[f"{name}.frames"] == n[f"{name}.frames"]  # each side samples its own bake's grids
                else f"{int(b[f'{name}.frames'])} before, {int(n[f'{name}.frames'])} now",
                f"{b[f'{name}.choose_s']:.3f}",
                f"{n[f'{name}.choose_s']:.3f}",
                f"{n[f'{name}.choose_s'] / b[f'{name}.choose_s']:.2f}×",
                f"{n[f'{name}.largest_s']:.4f}",
                f"{n[f'{name}.bake_s']:.3f}",
                f"{n[f'{name}.choose_s'] / n[f'{name}.bake_s']:.0%}",
                f"{n[f'{name}.bake_s'] / b[f'{name}.bake_s']:.2f}×",
            ]
        )
    lines += [markdown_table(head, rows), ""]
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    lines += [
        "The chooser's columns are this change (now / before: above 1 is slower); `bake()` carries the "
        f"machine's noise as well (a shared 2-core machine, load averages {load} at the end of the "
        "run): the chooser's share bounds what this change can move a bake by.",
        "",
    ]
    lines += [
        "The weights' own error, max / p99 over each clip's sampled frames, relative to the mesh's "
        "rest-pose diagonal (budget: max ≤ 2e-3, p99 ≤ 5e-4; what `verify` adds to it on these bakes "
        "is at the foot of the section). `chosen, 8-bit w0 (before)` is what bakes stored before w0's "
        f"low bits, `{CHOSEN}` what the bake stores now; `within {WIDE} steps` is the best worst-case "
        f"rounding on the 8-bit grid with every count within {WIDE} steps of the exact weight (the "
        "one-step bound relaxed); `w0 on 1/510` and `1/1020` round the one free weight of "
        "two-influence meshes to the nearest count of a grid with one and two more bits than UNORM8 "
        "(the nearest is the best at every frame: the chooser's pick for them, now). Each figure is the "
        "largest of any clip, as verify reports it.",
        "",
    ]
    labels_acc = [k for k in accuracy_rows[0] if isinstance(accuracy_rows[0][k], tuple)]
    finer = ["w0 on 1/510", "w0 on 1/1020"]
    head = ["asset", "mesh", "vertices", "clip of the worst p99", *labels_acc, *finer]
    rows = []
    meshes = dict.fromkeys((r["asset"], r["mesh"]) for r in accuracy_rows)
    for asset, mesh in meshes:
        mine = [r for r in accuracy_rows if (r["asset"], r["mesh"]) == (asset, mesh)]
        worst = max(mine, key=lambda r: r[CHOSEN][1])

        def over_clips(key, mine=mine):  # verify's figures: the largest max and p99 of any clip
            return max(r[key][0] for r in mine), max(r[key][1] for r in mine)

        rows.append(
            [asset, mesh, f"{mine[0]['vertices']:,}", worst["clip"]]
            + [_pair(over_clips(k)) for k in labels_acc]
            + [_pair(over_clips(k)) if k in mine[0] else "—" for k in finer]
        )
    lines += [markdown_table(head, rows, right={2, *range(4, len(head))}), ""]
    for r in accuracy_rows:
        if "extra" in r:
            e = r["extra"]
            lines.append(
                f"- {r['asset']} / {r['mesh']}: every vertex has two influences, so its one free weight "
                "has one nearest count, the best at every frame at once. On the 8-bit grid, adding up to "
                f"{EXTRA_COUNTS} counts of any third bone of the skeleton (the first weight anywhere "
                "within 3 steps) brings the median vertex's worst error from "
                f"{e['median worst, chosen']:.2e} "
                f"to {e['median worst']:.2e} and the worst vertex's from {e['max worst, chosen']:.2e} to "
                f"{e['max worst']:.2e}: no other bone moves along the two bones' difference, which is why "
                "w0 got a finer grid instead."
            )
    (b_label, b_rows), (n_label, n_rows) = sources.items()
    lines += [
        "",
        f"`bonevat verify` of Soldier's default bake with each source, max, p99 and the weights' step "
        f"side by side (**{b_label}** / **{n_label}**), the other error sources' largest steps now "
        "(relative to each mesh's diagonal):",
        "",
    ]
    others = [k for k in SOURCES if k != "weights"]
    head = ["clip", "mesh", "max before", "max now", "p99 before", "p99 now", "weights before"]
    head += ["weights now", *others]
    before_at = {(s["clip"], s["mesh"]): s for s in b_rows}
    rows = []
    for s in n_rows:
        b = before_at.get((s["clip"], s["mesh"]), {})

        def fig(row, key, fmt=".2e"):
            return format(row[key], fmt) if key in row else "—"

        rows.append(
            [s["clip"], s["mesh"], fig(b, "max"), fig(s, "max"), fig(b, "p99"), fig(s, "p99")]
            + [fig(b, "weights", ".1e"), fig(s, "weights", ".1e")]
            + [fig(s, k, ".1e") for k in others]
        )
    lines += [markdown_table(head, rows, right=set(range(2, len(head)))), ""]
    lines += [f"{line}" for line in machine_info()]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--worker":
        kind, *rest = argv[1:]
        if kind == "verify":
            print(json.dumps({"rows": verify_sources()}))
            return 0
        assert kind == "time"
        repeat, *assets = rest
        print(json.dumps(worker_time(assets, int(repeat))))
        return 0
    from _baseline import DEFAULT_BASELINE, interleaved, medians, sources

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--against", default=DEFAULT_BASELINE, help="the baseline commit (default %(default)s)")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--repeat", type=int, default=3, help="runs of each timing inside a worker")
    p.add_argument("--quick", action="store_true", help="one round of one run, RiggedSimple and Soldier")
    p.add_argument("--write", type=Path, default=None, help="write the section into this document")
    args = p.parse_args(argv)
    assets = ["RiggedSimple", "Soldier"] if args.quick else list(ASSETS)
    rounds, repeat = (1, 1) if args.quick else (args.rounds, args.repeat)
    srcs = sources(args.against)
    runs = interleaved(srcs, Path(__file__).resolve(), ["time", str(repeat), *assets], rounds)
    timing = {
        "labels": list(srcs),
        "medians": {k: medians(v) for k, v in runs.items()},
        "assets": assets,
        "rounds": rounds,
        "repeat": repeat,
    }
    acc = accuracy(assets)
    checked = interleaved(srcs, Path(__file__).resolve(), ["verify"], 1)
    src_rows = {label: got[0]["rows"] for label, got in checked.items()}
    command = "python bench/bench_weights.py" + "".join(f" {a}" for a in argv)
    text = document(timing, acc, src_rows, command)
    print(text)
    if args.write:
        write_sections(args.write, text)
        print(f"wrote {args.write}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
