"""Texture and vertex bytes of bone VAT against classic vertex VAT → docs/memory.md.

    python bench/memory_table.py --write docs/memory.md

For the shared assets (baked) and for a scaled library computed from the formulas (characters
sharing one skeleton, each with its own meshes, every clip for every character).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bonevat.bake import VERTEX_VAT_BYTES_PER_VERTEX_FRAME, BakeOptions, bake, vertex_vat_bytes
from bonevat.encode.layout import FIRST_FRAME_ROW, TEXEL_LAYOUTS

ASSETS = Path(__file__).resolve().parents[1] / "tests" / "assets"
NAMES = ["RiggedSimple", "CesiumMan", "Soldier", "RobotExpressive"]
TEXEL_BYTES = {"half": 8, "float": 16}
ATTRIBUTE_BYTES = 4 + 8  # COLOR_0 (4 × UNORM8) + TEXCOORD_1 (2 × float32) per vertex


def bone_texture_bytes(bones: int, frames: int, mode: str = "lbs", precision: str = "half") -> int:
    """(pivot row + frames) × bones × texels per bone × bytes per texel."""
    return (FIRST_FRAME_ROW + frames) * bones * TEXEL_LAYOUTS[mode].texels_per_bone * TEXEL_BYTES[precision]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path)
    ap.add_argument("--characters", type=int, default=20)
    ap.add_argument("--clips", type=int, default=50)
    ap.add_argument("--frames-per-clip", type=int, default=60)
    ap.add_argument("--vertices", type=int, default=20000, help="per character")
    ap.add_argument("--bones", type=int, default=65)
    args = ap.parse_args()
    lines = [
        "# Memory: bone VAT against vertex VAT",
        "",
        "Bone VAT stores every bone's transform per frame, once per skeleton; vertex VAT stores every",
        "vertex's position and normal per frame, per mesh. Formulas:",
        "",
        "- bone texture = (1 + frames) × bones × texels per bone (lbs 2, matrix 3, dqs 2) × 8 bytes",
        "  (RGBA16F) or 16 (RGBA32F); the extra row holds the bone pivots",
        "- bone VAT vertex attributes = vertices × 12 bytes (COLOR_0 4 × UNORM8, TEXCOORD_1 2 × float32; "
        "a half-float UV channel halves the 8)",
        f"- vertex VAT = vertices × frames × {VERTEX_VAT_BYTES_PER_VERTEX_FRAME} bytes (RGBA16F position + "
        "RGBA16F normal texel)",
        "",
        "## The shared assets (default bakes, every clip at 30 fps)",
        "",
        "| asset | bones | frames | vertices | bone texture | precision | vertex attributes | vertex VAT "
        "| ratio |",
        "|---|---:|---:|---:|---:|---|---:|---:|---:|",
    ]
    for name in NAMES:
        r = bake(ASSETS / f"{name}.glb", BakeOptions())
        frames = sum(c.frames for c in r.clips)
        verts = sum(m.vertex_count for m in r.meshes)
        bones, tex, vat = r.character.skeleton.count, r.texture_bytes, r.vertex_vat_bytes
        lines.append(
            f"| {name} | {bones} | {frames} | {verts:,} | {tex:,} | {r.precision} | "
            f"{r.vertex_attribute_bytes:,} | {vat:,} | {vat / tex:.0f}× |"
        )
        print(lines[-1], flush=True)
    c, k, f, v, b = args.characters, args.clips, args.frames_per_clip, args.vertices, args.bones
    frames = k * f
    bone = bone_texture_bytes(b, frames)
    attrs = c * v * ATTRIBUTE_BYTES
    vat = c * vertex_vat_bytes(v, frames)
    lines += [
        "",
        f"## A scaled library: {c} characters × {k} clips",
        "",
        f"{c} characters of {v:,} vertices each on one {b}-bone skeleton, {k} clips of {f} frames each "
        f"({frames:,} frames), every clip playable by every character, float16.",
        "",
        "| | formula | bytes | MiB |",
        "|---|---|---:|---:|",
        f"| bone texture (shared) | (1 + {frames:,}) × {b} × 2 × 8 | {bone:,} | {bone / 2**20:.1f} |",
        f"| bone VAT vertex attributes | {c} × {v:,} × 12 | {attrs:,} | {attrs / 2**20:.1f} |",
        f"| **bone VAT total** | | {bone + attrs:,} | {(bone + attrs) / 2**20:.1f} |",
        f"| **vertex VAT** | {c} × {v:,} × {frames:,} × 16 | {vat:,} | {vat / 2**20:,.0f} |",
        f"| ratio | | {vat / (bone + attrs):,.0f}× | |",
        "",
        "Adding a character costs bone VAT its vertex attributes only; adding a clip costs it one row per",
        "frame of the shared texture. Vertex VAT pays vertices × frames for each.",
        "",
        "Regenerate with `python bench/memory_table.py --write docs/memory.md`.",
        "",
    ]
    text = "\n".join(lines)
    if args.write:
        args.write.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
