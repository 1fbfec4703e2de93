"""Terminal summaries of a bake and of an inspected source. Plain text, one fact per line."""

from __future__ import annotations

import numpy as np

from bonevat.encode.skin import InfluenceStats


def _bytes(n: int) -> str:
    if n >= 1024 * 1024:
        return f"{n:,} bytes ({n / 2**20:.1f} MiB)"
    return f"{n:,} bytes ({n / 1024:.1f} KiB)" if n >= 1024 else f"{n} bytes"


def influence_lines(stats: InfluenceStats) -> list[str]:
    hist = stats.histogram
    parts = [f"{k}: {int(c)}" for k, c in enumerate(hist) if k > 0 and c > 0]
    lines = ["influences per vertex  " + ", ".join(parts)]
    if len(stats.lost):
        dropped = stats.lost > 0
        lines.append(
            f"weight lost keeping 4  max {stats.lost.max():.4g}, mean {stats.lost.mean():.3g}, "
            f"{int(dropped.sum())} vertices affected"
        )
    return lines


def bake_summary(result, out_dir) -> str:
    sk = result.character.skeleton
    lines = [f"baked {result.character.scene.path} → {out_dir}"]
    lines.append(f"  skeleton    {sk.count} bones, index layout {result.influences.name}")
    lines.append(f"  clips       {len(result.clips)}, {sum(c.frames for c in result.clips)} frames in all")
    for c in result.clips:
        lines.append(
            f"    {c.name:<20} {c.frames:>5} frames  {c.rate:6.2f} fps  {c.duration:7.3f} s"
            f"  {'closed loop' if c.closed else 'open (loop adds a wrap interval)'}"
        )
        if c.grid is not None and c.grid.how != "forced" and c.frames > 1:
            lines.append(f"      rate: {c.grid.reason}; {_bytes(result.clip_bytes(c))}")
    total = sum(m.vertex_count for m in result.meshes)
    lines.append(f"  meshes      {len(result.meshes)}, {total:,} vertices in all")
    for m in result.meshes[:12]:
        lines.append(f"    {m.name:<20} {m.vertex_count:>7,} vertices{'  (rigid)' if m.rigid else ''}")
    if len(result.meshes) > 12:
        lines.append(f"    ... and {len(result.meshes) - 12} more")
    fmt = "RGBA16F" if result.precision == "half" else "RGBA32F"
    lines.append(
        f"  texture     {result.layout.width}×{result.layout.height} {fmt} ({result.layout.mode}), "
        f"{_bytes(result.texture_bytes)}"
    )
    lines.append(f"  vertex data {_bytes(result.vertex_attribute_bytes)} of packed skin attributes")
    vat = result.vertex_vat_bytes
    if result.layout.mode == "vertex":
        # this bake is vertex VAT; the figure is the RGBA16F classic layout, for comparison
        compare = "the RGBA16F layout"
    else:
        compare = f"{vat / max(result.texture_bytes, 1):.0f}× the texture"
    lines.append(f"  vertex VAT  would need {_bytes(vat)} for these meshes and frames ({compare})")
    lines += mesh_lod_lines(result)
    if getattr(result, "mesh_lod_switch", None):
        from bonevat.lod.switch import switch_lines

        lines += switch_lines(result.mesh_lod_switch)
    lines += ["  " + s for s in influence_lines(result.influence_stats)]
    diag = max(result.scene_diagonal, 1e-30)
    lines.append(
        f"  accuracy    texture precision moves vertices ≤ {result.texture_drift:.3g} "
        f"({result.texture_drift / diag:.2e} of the character's {diag:.3g} diagonal); "
        f"transform fit ≤ {result.fit_error:.3g}"
    )
    lines.append(f"  warnings    {sum(w.loss for w in result.warnings)}")
    return "\n".join(lines)


def mesh_lod_lines(result) -> list[str]:
    """Per mesh LOD: its size, how far the simplifier got, and what vertex VAT would need for it
    against the one bone texture every LOD shares."""
    levels = getattr(result, "mesh_lods", None)
    if not levels:
        return []
    from bonevat.lod.levels import vertex_vat_per_level

    vat = vertex_vat_per_level(result)
    lines = [f"  mesh LODs   {len(levels)} beside LOD 0, every one skinned by the one bone texture"]
    for lv, v in zip(levels, vat[1:], strict=True):
        tris = sum(m.triangles for m in lv.items)
        tris0 = sum(m.lod0_triangles for m in lv.items)
        asked = f"asked {lv.requested:g}" if lv.requested is not None else "authored"
        lines.append(
            f"    LOD{lv.level} {asked:<11} {tris:>7,} triangles ({tris / max(tris0, 1):.3f} of LOD 0), "
            f"{lv.vertices:,} vertices, {_bytes(sum(m.vertex_attribute_bytes for m in lv.items))} of skin "
            f"attributes; vertex VAT would need {_bytes(v)} for it"
        )
    total = sum(vat)
    ratio = total / max(result.texture_bytes, 1)
    lines.append(
        f"    vertex VAT would need {_bytes(total)} for LOD 0 and its {len(levels)} LODs; bone VAT "
        f"needs the one texture, {_bytes(result.texture_bytes)} ({ratio:.0f}× less)"
    )
    return lines


def skeleton_tree(names: list[str], parents: np.ndarray) -> list[str]:
    children: dict[int, list[int]] = {}
    for b, p in enumerate(parents):
        children.setdefault(int(p), []).append(b)
    out: list[str] = []

    def walk(b: int, depth: int) -> None:
        out.append(f"{'  ' * depth}{b:>4} {names[b]}")
        for c in children.get(b, []):
            walk(c, depth + 1)

    for root in children.get(-1, []):
        walk(root, 0)
    return out
