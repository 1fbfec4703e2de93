"""What hardware filtering along the frame axis would cost in precision (not implemented).

    python bench/filter_precision.py [--bits 8] [--samples 64] [--modes lbs,matrix,dqs]

A bilinear sampler could blend the two frame rows of a texel in one fetch, halving the frame
fetches, but it blends with the fraction u rounded to the sampler's sub-texel precision
(``subTexelPrecisionBits``: at least 4 in Vulkan, 8 on most GPUs and on lavapipe) and in the filter's
own arithmetic. This measures the first part with the numpy decoder: every vertex of each shared
asset, skinned at times (a + u) / rate inside frame intervals (u random), against the same with u
cut to ``bits`` fractional bits (truncated, the worst case), relative to each mesh's diagonal.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bonevat.bake import BakeOptions, bake
from bonevat.decode import evaluate

ASSETS = Path(__file__).resolve().parents[1] / "tests" / "assets"
NAMES = ("RiggedSimple", "CesiumMan", "Soldier", "RobotExpressive")


def error(files, bits: int, samples: int, rng) -> tuple[float, float]:
    """(p99, max) over vertices and sampled times of |p(u) - p(u cut to bits)| / diagonal."""
    meta = files.meta
    diag = np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])
    errs = []
    for ci, clip in enumerate(meta["clips"]):
        if clip["frames"] < 2:
            continue
        for _ in range(samples):
            a = rng.integers(0, clip["frames"] - 1)
            u = rng.random()
            uq = np.floor(u * 2**bits) / 2**bits
            p, _ = evaluate(files, ci, (a + u) / clip["rate"], loop=False, normals=True)
            q, _ = evaluate(files, ci, (a + uq) / clip["rate"], loop=False, normals=True)
            errs.append(np.linalg.norm(p - q, axis=1) / diag)
    e = np.concatenate(errs)
    return float(np.percentile(e, 99)), float(e.max())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bits", type=int, default=8)
    ap.add_argument("--samples", type=int, default=64, help="sampled times per clip")
    ap.add_argument("--modes", default="lbs,matrix,dqs")
    args = ap.parse_args()
    import tempfile

    from bonevat.io.bake_reader import read_bake
    from bonevat.output import write_bake

    rng = np.random.default_rng(0)
    print(f"| asset | mode | p99 / diagonal, u cut to {args.bits} bits | max / diagonal |")
    print("|---|---|---:|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in NAMES:
            for mode in args.modes.split(","):
                baked = bake(ASSETS / f"{name}.glb", BakeOptions(mode=mode))
                files = read_bake(write_bake(baked, Path(tmp) / f"{name}-{mode}"))
                p99, mx = error(files, args.bits, args.samples, rng)
                print(f"| {name} | {mode} | {p99:.1e} | {mx:.1e} |", flush=True)


if __name__ == "__main__":
    main()
