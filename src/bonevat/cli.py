"""The ``bonevat`` command: parse, build options, call one API function, print a summary."""

from __future__ import annotations

import sys

import click

from bonevat import __version__
from bonevat.errors import InputError


def _warn(warnings) -> None:
    for w in warnings:
        click.echo(f"{'warning' if w.loss else 'note'}: {w.message}", err=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="bonevat")
def cli() -> None:
    """Bone-level vertex animation textures: bake once per skeleton, skin every mesh on the GPU."""


def _bake_options(fps, clips, precision, max_size, name, mode):
    from bonevat.bake import BakeOptions

    return BakeOptions(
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
                type=click.Choice(["lbs"]),
                default="lbs",
                show_default=True,
                help="Texel encoding: lbs = translation + quaternion, 2 texels per bone per frame.",
            ),
            click.option(
                "--fps",
                type=click.FloatRange(min=0, min_open=True),
                default=30.0,
                show_default=True,
                help="Sampling rate of every clip.",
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
                help="Largest texture dimension; rows beyond it wrap into column blocks.",
            ),
            click.option(
                "--name", default=None, help="Base name of the written files (default: source stem)."
            ),
        ]
    ):
        f = deco(f)
    return f


def _run_bake(source, output, **opts):
    from bonevat.bake import bake
    from bonevat.output import write_bake
    from bonevat.report import bake_summary

    result = bake(source, _bake_options(**opts))
    out = write_bake(result, output)
    click.echo(bake_summary(result, out))
    _warn(result.warnings)


@cli.command("bake")
@click.argument("source", type=click.Path(dir_okay=False))
@bake_options
def bake_cmd(source, output, **opts):
    """Bake SOURCE (.glb/.gltf) into a bone texture, an encoded GLB and bonevat.json."""
    _run_bake(source, output, **opts)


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
        _run_bake(src, output, **opts)


@cli.command("inspect")
@click.argument("source", type=click.Path(dir_okay=False))
def inspect_cmd(source):
    """Print SOURCE's skeleton, clips, meshes, influences and warnings; write nothing."""
    from bonevat.inspect_source import inspect_file, inspection_text

    click.echo(inspection_text(inspect_file(source)))


def main(argv: list[str] | None = None) -> int:
    """Entry point: exit 0 on success, 2 on bad input or usage with one line on stderr."""
    try:
        cli.main(args=argv, prog_name="bonevat", standalone_mode=False)
    except InputError as exc:
        click.echo(f"bonevat: error: {exc}", err=True)
        return 2
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("bonevat: aborted", err=True)
        return 130
    except click.ClickException as exc:
        cmd = exc.ctx.command_path if getattr(exc, "ctx", None) else "bonevat"
        click.echo(f"{cmd}: error: {exc.format_message()} (see --help)", err=True)
        return 2
    except BrokenPipeError:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
