"""The HTML report of ``bonevat verify --report``: plots to look at rather than tables to read."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from bonevat.errors import InputError
from bonevat.verify import SOURCES, VerifyReport, explain


def _plt():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise InputError("--report", "needs matplotlib", "pip install 'bonevat[report]'") from None
    return plt


def _per_frame(plt, report: VerifyReport, out: Path) -> str:
    n = len(report.clips)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n), squeeze=False)
    for ax, clip in zip(axes[:, 0], report.clips, strict=True):
        for m in clip.meshes:
            ax.plot(m.per_frame_rel, label=m.name, lw=1)
        ax.axhline(report.tolerance, color="crimson", ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.set_title(clip.name, fontsize=9, loc="left")
        ax.set_ylabel("max error / diag", fontsize=8)
        if len(clip.meshes) <= 6:
            ax.legend(fontsize=6, loc="upper right")
    axes[-1, 0].set_xlabel("frame")
    fig.tight_layout()
    fig.savefig(out / "error_per_frame.png", dpi=110)
    plt.close(fig)
    return "error_per_frame.png"


def _histogram(plt, report: VerifyReport, out: Path) -> str:
    rel = np.concatenate([m.per_vertex_rel for c in report.clips for m in c.meshes])
    fig, ax = plt.subplots(figsize=(7, 3))
    bins = np.logspace(np.log10(max(rel.min(), 1e-12)), np.log10(max(rel.max(), 1e-11)), 60)
    ax.hist(np.maximum(rel, bins[0]), bins=bins, color="steelblue")
    ax.set_xscale("log")
    ax.axvline(report.tolerance, color="crimson", ls="--", lw=0.8, label="tolerance")
    ax.set_xlabel("worst error per vertex over the sampled frames / mesh diagonal")
    ax.set_ylabel("vertices")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "error_histogram.png", dpi=110)
    plt.close(fig)
    return "error_histogram.png"


def _render(plt, report: VerifyReport, triangles: dict[str, np.ndarray], out: Path) -> tuple[str, str]:
    """Every mesh at the worst frame of the worst clip, front view, triangles coloured by error."""
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import LinearSegmentedColormap

    # light grey at no error, so the silhouette reads against the white page; red at the tolerance
    cmap = LinearSegmentedColormap.from_list("bonevat_error", ["#d9d9d9", "#f4a261", "#c1121f"])
    clip = max(report.clips, key=lambda c: c.combined("frames")["max_rel_error"])
    fig, ax = plt.subplots(figsize=(6, 7))
    polys, values, depth = [], [], []
    for m in clip.meshes:
        pos = m.positions_at_worst
        err = m.errors_at_worst / max(m.diagonal, 1e-30)
        tri = triangles.get(m.name)
        if tri is None or not len(tri):
            ax.scatter(pos[:, 0], pos[:, 1], c=err, s=2, cmap=cmap, vmin=0, vmax=report.tolerance)
            continue
        polys.append(pos[tri][:, :, :2])
        values.append(err[tri].mean(axis=1))
        depth.append(pos[tri][:, :, 2].mean(axis=1))
    if polys:
        p, v, z = np.concatenate(polys), np.concatenate(values), np.concatenate(depth)
        order = np.argsort(z)  # painter's order, far to near, for a +z camera
        coll = PolyCollection(p[order], array=v[order], cmap=cmap, edgecolors="face", linewidths=0.1)
        coll.set_clim(0, report.tolerance)
        ax.add_collection(coll)
        fig.colorbar(coll, ax=ax, label="error / mesh diagonal", shrink=0.7)
        ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_axis_off()
    worst = max(clip.meshes, key=lambda m: m.frames.max_rel_error)
    ax.set_title(f"{clip.name} at t = {worst.worst_time:.3f} s", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "worst_frame.png", dpi=110)
    plt.close(fig)
    return "worst_frame.png", clip.name


def _mesh_lods_html(section: dict | None) -> str:
    """The mesh LOD × influences table measured anew from the LOD files, and any broken LOD."""
    if section is None:
        return ""
    from bonevat.lod.error import INFLUENCES

    out = ["<h2>Mesh LODs</h2>"]
    sw = section["switch"]
    if sw is not None:
        out.append(
            f"<p>Error of each mesh LOD with each influence count against LOD 0 with 4 (largest over the "
            f"meshes, of each mesh's diagonal) and the distance beyond which it covers at most "
            f"{sw['pixels']:g} px at {sw['resolution']} px, {sw['fov_degrees']:g}° vertical"
            " field of view.</p>"
        )
        head = "".join(f"<th>{m} influences</th>" for m in INFLUENCES)
        rows = []
        for k in sorted({r["level"] for r in sw["rows"]}):
            cells = {r["influences"]: r for r in sw["rows"] if r["level"] == k}
            rows.append(
                f"<tr><td>LOD {k}</td>"
                + "".join(
                    f"<td>{cells[m]['error']:.2e} @ {cells[m]['distance']:.3g}</td>"
                    if m in cells
                    else "<td>-</td>"
                    for m in INFLUENCES
                )
                + "</tr>"
            )
        out.append(f"<table><tr><th>level</th>{head}</tr>{''.join(rows)}</table>")
    problems = "".join(f"<li>{html.escape(p)}</li>" for p in section["problems"])
    verdict = "PASS" if section["pass"] else "FAIL"
    out.append(f'<p class="{verdict}">{verdict}</p>' + (f"<ul>{problems}</ul>" if problems else ""))
    return "\n".join(out)


def write_report(report: VerifyReport, out_dir: str | Path, triangles: dict | None = None) -> Path:
    """Write index.html and its PNGs into ``out_dir``; returns the HTML path."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if triangles is None:
        from bonevat.io.bake_reader import read_bake

        triangles = {}
        for name, prims in read_bake(report.folder).meshes:
            offset, tris = 0, []
            for p in prims:
                if p.indices is not None:
                    tris.append(p.indices.reshape(-1, 3) + offset)
                offset += len(p.positions)
            triangles[name] = np.concatenate(tris) if tris else None
    frames_png = _per_frame(plt, report, out)
    hist_png = _histogram(plt, report, out)
    render_png, render_clip = _render(plt, report, triangles, out)
    d = report.to_dict()
    rows = []
    for c in d["clips"]:
        for m in c["meshes"]:
            mid = m["midpoints"]["max_rel_error"] if m["midpoints"] else float("nan")
            scene = (m["midpoints"] or {}).get("max_scene_rel")
            scene = float("nan") if scene is None else scene
            rows.append(
                f"<tr><td>{html.escape(c['name'])}</td><td>{html.escape(m['name'])}</td>"
                f"<td>{m['max_rel_error']:.2e}</td><td>{m['p99_rel_error']:.2e}</td>"
                f"<td>{m['mean_rel_error']:.2e}</td><td>{m['normal_max_deg']:.3f}</td><td>{mid:.2e}</td><td>{scene:.2e}</td>"
                + "".join(f"<td>{m['sources'][s]:.1e}</td>" for s in SOURCES)
                + "</tr>"
            )
    notes = "".join(f"<li>{html.escape(x)}</li>" for x in explain(report)) or "<li>none</li>"
    verdict = "PASS" if d["pass"] else "FAIL"
    scene_text = f" {d['scene_diagonal']:.3g}" if d.get("scene_diagonal") else ""
    mids = d["midpoints"]
    if "max_scene_rel" in mids:
        scene_text += (
            f"; overall max {mids['max_rel_error']:.2e} of the meshes' diagonals, "
            f"{mids['max_scene_rel']:.2e} of the character's"
        )
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>bonevat verify: {html.escape(Path(report.folder).name)}</title>
<style>body{{font:14px system-ui,sans-serif;margin:2em;max-width:1100px}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 6px;text-align:right}} td:nth-child(-n+2){{text-align:left}}
.PASS{{color:#170}} .FAIL{{color:#b00}}</style></head><body>
<h1>bonevat verify — <span class="{verdict}">{verdict}</span></h1>
<p>Bake <code>{html.escape(report.folder)}</code> against <code>{html.escape(report.source)}</code>.
Errors are distances between the decoded GPU result and the source rig skinned in float64, relative to
each mesh's bounding-box diagonal, at every sampled frame (and, in the midpoint columns, halfway between
frames, relative to the mesh's diagonal and to the character's{scene_text}).
Tolerance: max ≤ {report.tolerance:.1e}, p99 ≤ {d["p99_tolerance"]:.1e}.</p>
<p>Overall: max {d["max_rel_error"]:.2e}, p99 {d["p99_rel_error"]:.2e}.</p>
<h2>Over budget</h2><ul>{notes}</ul>
<h2>Figures</h2>
<table><tr><th>clip</th><th>mesh</th><th>max</th><th>p99</th><th>mean</th><th>normal max °</th>
<th>midpoint max</th><th>midpoint max (character)</th>{"".join(f"<th>{s}</th>" for s in SOURCES)}</tr>
{"".join(rows)}</table>
{_mesh_lods_html(report.mesh_lods)}
<h2>Error per frame</h2><img src="{frames_png}" alt="error per frame">
<h2>Error histogram</h2><img src="{hist_png}" alt="error histogram">
<h2>Worst frame ({html.escape(render_clip)})</h2><img src="{render_png}" alt="mesh coloured by error">
</body></html>
"""
    path = out / "index.html"
    path.write_text(page)
    return path
