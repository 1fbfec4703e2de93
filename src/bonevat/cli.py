"""The ``bonevat`` command: parse, build options, call one API function, print a summary."""

from __future__ import annotations

import contextlib
import os
import sys
import traceback
import warnings
from pathlib import Path

import click
import numpy as np

from bonevat import __version__
from bonevat.errors import BonevatError, one_line


def _warn(warnings) -> None:
    for w in warnings:
        click.echo(f"{'warning' if w.loss else 'note'}: {w.message}", err=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="bonevat")
def cli() -> None:
    """Bone-level vertex animation textures: bake once per skeleton, skin every mesh on the GPU."""


def _bake_options(
    fps,
    clips,
    precision,
    max_size,
    name,
    mode,
    weight_bits=8,
    rebind=False,
    engines=(),
    root_motion="auto",
    lods=(),
    lod_lock="soft",
):
    from bonevat.bake import BakeOptions

    return BakeOptions(
        lods=lods,
        lod_lock=lod_lock,
        root_motion=root_motion,
        engines=tuple(dict.fromkeys(e.strip() for e in ",".join(engines).split(",") if e.strip())) or None,
        rebind=rebind,
        weight_bits=weight_bits,
        mode=mode,
        fps=fps,
        clips=tuple(c.strip() for c in clips.split(",") if c.strip()) if clips else None,
        precision=precision,
        max_size=max_size,
        name=name,
        progress=True,
    )


def bake_options(f):
    """The options every baking command shares."""
    for deco in reversed(
        [
            click.option(
                "-o",
                "--output",
                "output",
                required=True,
                type=click.Path(file_okay=False),
                help="Output folder (replaced if it holds an earlier bake).",
            ),
            click.option(
                "--mode",
                type=click.Choice(["lbs", "matrix", "dqs", "vertex"]),
                default="lbs",
                show_default=True,
                help="Texel encoding: lbs = translation + quaternion (2 texels per bone per frame), "
                "matrix = 3×4 rows (3), dqs = dual quaternion (2); vertex = classic vertex VAT baseline.",
            ),
            click.option(
                "--fps",
                type=click.FloatRange(min=0, min_open=True),
                default=None,
                help="Sampling rate of every clip (default: each clip's own, a multiple of its key "
                "rate chosen so that the error halfway between frames stays within budget).",
            ),
            click.option("--clips", default=None, help="Comma-separated clip names to bake (default: all)."),
            click.option(
                "--precision",
                type=click.Choice(["half", "float", "auto"]),
                default="auto",
                show_default=True,
                help="Texture format: half = RGBA16F, float = RGBA32F, auto = half unless its drift "
                "is over tolerance.",
            ),
            click.option(
                "--max-size",
                type=click.IntRange(min=2),
                default=8192,
                show_default=True,
                help="Largest texture dimension; a wider frame spans several rows, more rows wrap into "
                "column blocks: whatever fits in max-size² texels bakes.",
            ),
            click.option(
                "--name", default=None, help="Base name of the written files (default: source stem)."
            ),
            click.option(
                "--weight-bits",
                type=click.Choice(["8", "16"]),
                default="8",
                show_default=True,
                callback=lambda ctx, param, value: int(value),
                help="COLOR_0 weights as UNORM8 (every engine) or UNORM16 (engines keeping 16-bit colours).",
            ),
            click.option(
                "--root-motion",
                type=click.Choice(["auto", "keep", "extract"]),
                default="auto",
                show_default=True,
                help="extract = take the root's ground travel and yaw out of the bones into a per-clip "
                "curve (walk cycles loop in place; engines move instances by it), keep = leave it in the "
                "bones, auto = extract when some clip travels (docs/shaders.md, Root motion).",
            ),
            click.option(
                "--engine",
                "engines",
                multiple=True,
                metavar="NAME[:VERSION][,NAME]",
                help="Engines the bake is for: unreal, unity, godot, three, wgpu. Each must be able to hold "
                "the bake, and gets its shaders in shaders/<engine>/ and its import settings printed. "
                "Unreal takes the version whose glTF importer the bake is for (unreal:5.4, unreal:4.27, "
                "unreal:interchange, unreal:legacy; docs/engines/unreal.md); plain unreal serves both "
                "importers. Default: every engine that can hold it.",
            ),
            click.option(
                "--lods",
                default=None,
                callback=lambda ctx, param, value: _parse_lods(value),
                metavar="F1,F2,...",
                help="Generate mesh LODs at these triangle fractions of LOD 0 (strictly decreasing, each "
                "in (0, 1)), written as <name>_LOD<k>.glb and skinned by the same bone texture "
                "(docs/lods.md).",
            ),
            click.option(
                "--lod-lock",
                type=click.Choice(["all", "bones", "seams", "none", "soft"]),
                default="soft",
                show_default=True,
                help="Vertices the LOD simplifier keeps in place: attribute seams and bone boundaries "
                "(all), one of them, none (smaller LODs, seams and joints less faithful), or soft (all "
                "while the fraction allows, then bone boundaries, then seams give way).",
            ),
        ]
    ):
        f = deco(f)
    return f


def _parse_lods(value: str | None) -> tuple[float, ...]:
    """``--lods 0.5,0.2,0.05`` → (0.5, 0.2, 0.05); the bake checks range and order."""
    if value is None:
        return ()
    out = []
    for part in value.split(","):
        try:
            out.append(float(part))
        except ValueError:
            raise click.BadParameter(f"'{part.strip()}' is not a number (give e.g. 0.5,0.2,0.05)") from None
    return tuple(out)


def _run_bake(source, output, include_source=False, **opts):
    from bonevat.bake import bake
    from bonevat.output import write_bake
    from bonevat.report import bake_summary

    result = bake(source, _bake_options(**opts))
    out = write_bake(result, output, include_source=include_source)
    click.echo(bake_summary(result, out))
    _warn(result.warnings)


@cli.command("bake")
@click.argument("sources", nargs=-1, required=True, type=click.Path(dir_okay=False))
@bake_options
@click.option(
    "--rebind", is_flag=True, help="Carry meshes bound at another bind pose into the first source's skeleton."
)
def bake_cmd(sources, output, **opts):
    """Bake SOURCES (.glb/.gltf, .usd/.usda/.usdc/.usdz, .fbx/.blend through Blender) into a bone
    texture, an encoded GLB and bonevat.json.

    Several sources share the first skinned one's skeleton: meshes bound to it (bodies, outfits,
    props) and animation-only files, matched by joint name; one texture holds every clip.
    """
    _run_bake(list(sources), output, **opts)


@cli.command("demo")
@bake_options
def demo_cmd(output, **opts):
    """Bake the built-in procedural creature (no files needed)."""
    import tempfile
    from pathlib import Path

    from bonevat.demo import creature_glb

    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "creature.glb"
        src.write_bytes(creature_glb())
        _run_bake(src, output, include_source=True, **opts)
    click.echo(demo_next_step(output))


def demo_next_step(output) -> str:
    """The demo's last line: the command, ready to paste into a shell, that shows the bake."""
    import shlex

    return f"see it: bonevat view {shlex.quote(str(output))}  (a browser viewer on http://127.0.0.1:8000/)"


@cli.command("inspect")
@click.argument("source", type=click.Path(dir_okay=False))
def inspect_cmd(source):
    """Print SOURCE's skeleton, clips, meshes, influences and warnings; write nothing."""
    from bonevat.inspect_source import inspect_file, inspection_text

    click.echo(inspection_text(inspect_file(source)))


@cli.command("blender-addon")
@click.option(
    "--zip",
    "zip_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write the add-on as a Blender 4.2+ extension that carries bonevat and its dependencies as "
    "wheels, for Edit > Preferences > Get Extensions > Install from Disk.",
)
@click.option(
    "--platform",
    "platforms",
    multiple=True,
    metavar="PLATFORM",
    help="Blender platform the extension's wheels are for (linux-x64, linux-arm64, macos-x64, "
    "macos-arm64, windows-x64, windows-arm64); repeat for several (default: this machine's).",
)
@click.option(
    "--python-version",
    default="3.11",
    show_default=True,
    help="The Python of the Blender it is for (3.11: Blender 4.2 to 5.0; 3.13: Blender 5.1).",
)
def blender_addon_cmd(zip_path, platforms, python_version):
    """Print where bonevat's Blender add-on (File > Export > bonevat) lives, or write it as an
    extension zip (its wheels come from the package index through pip)."""
    from bonevat.blender_export import addon_folder

    if zip_path is None:
        click.echo(addon_folder())
        return
    from bonevat.blender_extension import write_extension

    click.echo(write_extension(zip_path, platforms=platforms, python_version=python_version).text)


@cli.command("verify")
@click.argument("folder", type=click.Path(file_okay=False))
@click.option(
    "--source",
    type=click.Path(dir_okay=False),
    default=None,
    help="The source rig (default: the path recorded in bonevat.json).",
)
@click.option(
    "--tolerance",
    type=click.FloatRange(min=0, min_open=True),
    default=2e-3,
    show_default=True,
    help="Largest error allowed, relative to each mesh's diagonal; the p99 must meet a quarter of it.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON on stdout.")
@click.option(
    "--report",
    "report_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Write an HTML report with plots into this folder.",
)
@click.option(
    "--midpoints/--no-midpoints",
    default=True,
    show_default=True,
    help="Also evaluate halfway between frames (frame interpolation error).",
)
@click.option(
    "--reference",
    type=click.Choice(["spec", "blender", "usd"]),
    default="spec",
    show_default=True,
    help="blender: also check the reference against Blender's importer and deformation (needs bpy); "
    "usd: against UsdSkel's own skinning of a USD source (needs usd-core).",
)
@click.option(
    "--crossfade",
    is_flag=True,
    help="Also measure cross-fades (w = 0.25, 0.5, 0.75) of every pair of clips against the rig "
    "blended joint by joint; reported, not judged.",
)
@click.option(
    "--influences",
    type=click.Choice(["4", "2", "1"]),
    default="4",
    show_default=True,
    help="Skin with the strongest N influences, renormalised (the shaders' BV_INFLUENCES LOD).",
)
def verify_cmd(folder, source, tolerance, as_json, report_dir, midpoints, reference, crossfade, influences):
    """Measure the bake in FOLDER against its source rig. Exit 0 within tolerance, 1 if not."""
    import json

    from bonevat.verify import report_text, verify

    report = verify(
        folder,
        source=source,
        tolerance=tolerance,
        midpoints=midpoints,
        reference=reference,
        crossfade=crossfade,
        influences=int(influences),
    )
    if report_dir:
        from bonevat.verify_report import write_report

        write_report(report, report_dir)
    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=2))
    else:
        click.echo(report_text(report))
        if report_dir:
            click.echo(f"report: {report_dir}/index.html")
    raise click.exceptions.Exit(0 if report.passed else 1)


def _parse_blend(text: str) -> tuple[str, float, float]:
    """``--blend CLIP:TIME:W`` → (clip, time, w); the clip name may itself hold colons."""
    parts = text.rsplit(":", 2)
    try:
        clip, t_b, w = parts[0], float(parts[1]), float(parts[2])
    except (IndexError, ValueError):
        raise click.BadParameter(f"'{text}' is not CLIP:TIME:W", param_hint="--blend") from None
    if not 0.0 <= w <= 1.0:
        raise click.BadParameter(f"the weight {w:g} is outside 0..1", param_hint="--blend")
    return clip, t_b, w


def _parse_fade(text: str | None) -> tuple[str, str, float, float] | None:
    """``--fade A:B:START:LENGTH`` → (a, b, start, length); clip A's name may hold colons."""
    if text is None:
        return None
    parts = text.rsplit(":", 3)
    try:
        a, b, start, length = parts[0], parts[1], float(parts[2]), float(parts[3])
    except (IndexError, ValueError):
        raise click.BadParameter(f"'{text}' is not A:B:START:LENGTH", param_hint="--fade") from None
    if not length >= 0.0:
        raise click.BadParameter(f"the fade length {length:g} is negative", param_hint="--fade")
    return a, b, start, length


@cli.command("eval")
@click.argument("folder", type=click.Path(file_okay=False))
@click.option("--clip", required=True, help="Clip name.")
@click.option("--time", "t", type=float, required=True, help="Seconds from the clip's start.")
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="Where to write the .npy array: (V, 3) float32 positions, (V, 6) with --normals; --previous "
    "appends 3 columns.",
)
@click.option("--normals", is_flag=True, help="Append the skinned normals: columns 3..5.")
@click.option("--clamp", is_flag=True, help="Clamp time to the clip instead of looping.")
@click.option(
    "--interpolate/--no-interpolate",
    default=True,
    show_default=True,
    help="Blend the neighbouring frames, as the shaders do by default.",
)
@click.option(
    "--blend",
    default=None,
    metavar="CLIP:TIME:W",
    help="Cross-fade to CLIP at TIME by weight W (0: --clip, 1: CLIP), as bv_skin_blend does.",
)
@click.option(
    "--blend-space",
    type=click.Choice(["mesh", "joint"]),
    default="mesh",
    show_default=True,
    help="With --blend: mesh (bv_skin_blend, per bone) or joint (bv_pose_pass + bv_skin_pose: every "
    "joint's local transform blended, the hierarchy composed).",
)
@click.option(
    "--root-motion",
    "add_root",
    is_flag=True,
    help="Add the extracted root motion back (loops accumulate): where the engine draws the instance.",
)
@click.option(
    "--previous",
    "dt",
    type=float,
    default=None,
    help="Also the positions at TIME − DT, the previous frame's time (motion vectors; looping wraps, "
    "--clamp clamps): the last 3 columns.",
)
def eval_cmd(folder, clip, t, output, normals, clamp, interpolate, blend, blend_space, add_root, dt):
    """Write the skinned vertices the shaders produce for FOLDER's CLIP at TIME (the decoder)."""
    import numpy as np

    from bonevat.decode import evaluate, evaluate_blend, evaluate_root_motion
    from bonevat.io.bake_reader import read_bake

    files = read_bake(folder)
    if dt is not None and (blend or add_root):
        raise click.BadParameter("takes neither --blend nor --root-motion", param_hint="--previous")
    opts = {"loop": not clamp, "interpolate": interpolate, "normals": normals}
    if blend:
        clip_b, t_b, w = _parse_blend(blend)
        if files.meta["mode"] == "vertex":
            raise click.BadParameter("a vertex-VAT bake has no bones to cross-fade", param_hint="--blend")
        if add_root:
            raise click.BadParameter("a cross-fade has no single root motion", param_hint="--root-motion")
        try:
            pos, nrm = evaluate_blend(
                files, files.clip_index(clip), t, files.clip_index(clip_b), t_b, w, space=blend_space, **opts
            )
        except ValueError as exc:  # the joint-space fade's refusals (a bake without bones[].bind, …)
            raise click.BadParameter(f"{folder}: {exc}", param_hint="--blend-space") from None
    else:
        pos, nrm = (evaluate_root_motion if add_root else evaluate)(files, files.clip_index(clip), t, **opts)
    out = np.concatenate([pos, nrm], axis=1) if normals else pos
    if dt is not None:
        from bonevat.decode import evaluate_motion

        _, previous = evaluate_motion(files, files.clip_index(clip), t, dt, not clamp, interpolate)
        out = np.concatenate([out, previous], axis=1)
    np.save(output, out.astype(np.float32))
    click.echo(f"wrote {output}: {out.shape[0]} vertices × {out.shape[1]} float32")


@cli.command("preview")
@click.argument("folder", type=click.Path(file_okay=False))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="A .png for one frame, a .gif for --frames > 1.",
)
@click.option("--count", type=click.IntRange(min=1), default=400, show_default=True, help="Instances.")
@click.option(
    "--time", "t", type=float, default=0.0, show_default=True, help="Scene time of the first frame."
)
@click.option("--frames", type=click.IntRange(min=1), default=1, show_default=True, help="Frames to render.")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True), default=15.0, show_default=True)
@click.option("--size", default="1280x720", show_default=True, help="WIDTHxHEIGHT in pixels.")
@click.option("--seed", type=int, default=0, show_default=True, help="Varies clips' start and speed.")
@click.option(
    "--compare",
    is_flag=True,
    help="Three panels: the CPU-skinned rig, the bone VAT, and the rig tinted by their distance.",
)
@click.option(
    "--fade",
    default=None,
    metavar="A:B:START:LENGTH",
    help="Every instance plays clip A, then cross-fades into B from scene time START over LENGTH s.",
)
@click.option(
    "--fade-space",
    type=click.Choice(["joint", "mesh"]),
    default=None,
    help="The fade's blend: joint (the pose pass: every joint's local transform blended, the "
    "hierarchy composed; the default where the bake stores bones[].bind) or mesh (bv_skin_blend).",
)
@click.option(
    "--lod",
    default="0",
    show_default=True,
    metavar="K|auto",
    help="Mesh LOD every instance draws (0: the bake's GLB; K: its <name>_LOD<K>.glb), or auto: each "
    "instance's from its distance to the camera and the bake's switch distances (mesh_lods.switch).",
)
def preview_cmd(folder, output, count, t, frames, fps, size, seed, compare, fade, fade_space, lod):
    """Render a crowd of FOLDER's bake headless through wgpu, each instance with its own playback."""
    import sys

    from tqdm import tqdm

    from bonevat.render.preview import PreviewOptions, render, save

    try:
        width, height = (int(x) for x in size.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{size!r} is not WIDTHxHEIGHT", param_hint="--size") from None
    options = PreviewOptions(
        count=count,
        width=width,
        height=height,
        time=t,
        frames=frames,
        fps=fps,
        seed=seed,
        fade=_parse_fade(fade),
        fade_space=fade_space,
        lod=_parse_lod(lod),
    )
    if compare and options.lod != 0:
        raise click.BadParameter("--lod does not combine with --compare", param_hint="--lod")
    if compare and fade:
        raise click.BadParameter("--fade does not combine with --compare", param_hint="--fade")
    if compare:
        from bonevat.render.compare import render_compare

        images = [
            render_compare(folder, PreviewOptions(**{**options.__dict__, "time": t + k / fps}))
            for k in range(frames)
        ]
        save(images, output, fps)
        click.echo(f"wrote {output}: reference | bone VAT | error, {count} instances, {frames} frame(s)")
        return
    with tqdm(
        total=frames,
        desc="rendering",
        unit="frame",
        file=sys.stderr,
        disable=frames < 2 or not sys.stderr.isatty(),
        leave=False,
    ) as bar:
        images = render(folder, options, progress=bar.update)
    save(images, output, fps)
    click.echo(f"wrote {output}: {count} instances, {frames} frame(s) of {width}×{height}")


def _parse_lod(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        level = int(text)
    except ValueError:
        level = -1
    if level < 0:
        raise click.BadParameter(f"{text!r} is not a LOD level (0, 1, ...) or auto", param_hint="--lod")
    return level


@cli.command("batch")
@click.argument("manifest", type=click.Path(dir_okay=False))
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="Worker processes.")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local", show_default=True)
@click.option("--scheduler", default=None, help="Dask scheduler address (with --executor dask).")
@click.option(
    "--blas-threads",
    type=click.IntRange(min=0),
    default=None,
    help="BLAS threads per worker (default: the cores shared out among the jobs; 0: the libraries' own).",
)
def batch_cmd(manifest, jobs, executor, scheduler, blas_threads):
    """Bake every skeleton of a TOML MANIFEST; skip outputs that are up to date. Exit 2 if any failed."""
    import sys

    from tqdm import tqdm

    from bonevat.batch import batch_table, read_manifest, run_batch

    items = read_manifest(manifest)
    with tqdm(
        total=len(items),
        desc="baking",
        unit="item",
        file=sys.stderr,
        disable=not sys.stderr.isatty(),
        leave=False,
    ) as bar:
        outcomes = run_batch(
            items,
            jobs=jobs,
            executor=executor,
            scheduler=scheduler,
            progress=bar.update,
            blas_threads=blas_threads,
        )
    click.echo(batch_table(outcomes))
    raise click.exceptions.Exit(2 if any(o.status == "failed" for o in outcomes) else 0)


@cli.command("shader-stats")
@click.option(
    "--write",
    "write_to",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the table as Markdown to this file.",
)
def shader_stats_cmd(write_to):
    """Texel fetches and SPIR-V instructions per vertex for each mode, beside two baselines."""
    import tempfile
    from pathlib import Path

    from bonevat.bake import BakeOptions, bake
    from bonevat.demo import creature_glb
    from bonevat.io.metadata import build_metadata
    from bonevat.shaders.stats import crossfade_stats, lod_stats, lod_table, shader_stats, stats_table
    from bonevat.shaders.stats import root_motion_stats as root_stats
    from bonevat.shaders.stats import root_motion_table as root_table

    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "creature.glb"
        src.write_bytes(creature_glb())
        metas = {
            m: build_metadata(bake(src, BakeOptions(mode=m)), {"texture": "", "meshes": ""})
            for m in ("lbs", "matrix", "dqs")
        }
        extract = {m: BakeOptions(mode=m, root_motion="extract") for m in ("lbs", "matrix", "dqs")}
        root_metas = {
            m: build_metadata(bake(src, o), {"texture": "", "meshes": ""}) for m, o in extract.items()
        }
    from bonevat.shaders.stats import even_frames, sections_stats, sections_table

    sectioned, metas = metas, {m: even_frames(meta) for m, meta in metas.items()}
    table = stats_table(shader_stats(metas) + crossfade_stats(metas))
    table += "\n\n" + sections_table(sections_stats(sectioned))
    table += "\n\n" + lod_table(lod_stats(metas))
    table += "\n\n" + root_table(root_stats(root_metas))
    from bonevat.shaders.stats import motion_stats, motion_table

    table += "\n\nMotion vectors (bv_skin_motion: the vertex at t and at t − dt):\n\n"
    table += motion_table(motion_stats(metas))
    from bonevat.shaders.stats import joint_stats

    table += (
        "\n\nJoint-space cross-fades (bv_skin_pose: a fading instance's vertex; bv_pose_pass: one bone of "
    )
    table += "one fading slot, its ancestor loop counted once):\n\n"
    table += stats_table(joint_stats(metas))
    click.echo(table)
    if write_to:
        Path(write_to).write_text(table + "\n")


#: Exit status for a failure that is bonevat's fault, not the input's (sysexits' EX_SOFTWARE).
EXIT_INTERNAL = 70


@cli.command("view")
@click.argument("folder", type=click.Path(file_okay=False))
@click.option(
    "--port", type=click.IntRange(0, 65535), default=8000, show_default=True, help="0: any free port."
)
@click.option(
    "--three",
    type=click.Path(file_okay=False),
    default=None,
    help="A three.js npm package folder to serve instead of the copy bonevat ships (or $BONEVAT_THREE).",
)
@click.option(
    "--stadium",
    type=click.IntRange(1, 1_000_000),
    default=None,
    metavar="N",
    help="Seat N instances in a stadium bowl, drawn by mesh LOD and culled per cell (bonevat-three/lod).",
)
@click.option(
    "--engine",
    type=click.Choice(["three", "babylon"]),
    default="three",
    show_default=True,
    help="The engine drawing the crowd: three.js (bonevat-three) or Babylon.js (bonevat-babylon).",
)
def view_cmd(folder, port, three, stadium, engine):
    """Serve a browser viewer of FOLDER's bake on 127.0.0.1 (three.js, bonevat-three; or Babylon.js,
    bonevat-babylon); Ctrl-C stops."""
    from bonevat.web.server import StaticServer
    from bonevat.web.view import ENGINE_PAGES, view_routes

    if stadium is not None and engine != "three":
        raise click.BadParameter("the stadium is drawn by three.js only", param_hint="--stadium")

    routes = view_routes(folder, three)
    try:
        server = StaticServer(routes, port=port)
    except OSError as exc:
        raise click.BadParameter(
            f"cannot listen on 127.0.0.1:{port} ({exc.strerror})", param_hint="--port"
        ) from None
    url = (
        server.url + ENGINE_PAGES[engine] if stadium is None else f"{server.url}stadium.html?count={stadium}"
    )
    click.echo(f"bonevat view: {url} (Ctrl-C to stop)")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    click.echo("bonevat view: stopped")


#: Environment variables through which a user sets the BLAS threads: then bonevat leaves them be.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _blas_threads():
    """One BLAS thread for a command, unless the environment sets the threads. bonevat's products
    are small and skinny (blocks of vertices × a few bones): measured on verify of a 34,158-vertex,
    1,047-frame character (2 cores), two OpenBLAS threads were 5% faster than one on an idle
    machine at twice the CPU time, and 1.8× slower than one beside other work, where they spin."""
    if any(v in os.environ for v in BLAS_THREAD_VARIABLES):
        return contextlib.nullcontext()
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1, user_api="blas")


def main(argv: list[str] | None = None) -> int:
    """Entry point: exit 0 on success, 2 on bad input or usage with one line on stderr.

    Numpy's floating-point warnings are silenced: what they would flag (an overflow, a NaN) is
    caught where it matters, since the reader refuses non-finite input and nothing non-finite is
    ever written. An exception that is not bonevat's own is a bug: one line says so and the exit
    status is 70 (``BONEVAT_DEBUG=1`` shows the traceback).
    """
    try:
        with np.errstate(all="ignore"), warnings.catch_warnings(), _blas_threads():
            warnings.simplefilter("ignore", RuntimeWarning)
            # without standalone mode click returns a command's Exit code instead of raising it
            code = cli.main(args=argv, prog_name="bonevat", standalone_mode=False)
    except BonevatError as exc:
        click.echo(f"bonevat: error: {exc}", err=True)
        return 2
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("bonevat: aborted", err=True)
        return 130
    except click.ClickException as exc:
        cmd = exc.ctx.command_path if getattr(exc, "ctx", None) else "bonevat"
        click.echo(f"{cmd}: error: {one_line(exc.format_message())} (see --help)", err=True)
        return 2
    except BrokenPipeError:
        return 0
    except MemoryError:
        click.echo("bonevat: error: out of memory (the input needs more than this machine has)", err=True)
        return 2
    except Exception as exc:
        if os.environ.get("BONEVAT_DEBUG"):
            raise
        frame = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{Path(frame.filename).name}:{frame.lineno}"
        message = one_line(f"{exc.__class__.__name__}: {exc}")[:200]
        click.echo(f"bonevat: internal error ({message} at {where}); please report it", err=True)
        return EXIT_INTERNAL
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
