"""Benchmark of ``bonevat.bake.bake``: the sample assets and a scaled synthetic animation library.

Run from the repository root::

    python bench/bench_bake.py                                # full run, prints Markdown tables
    python bench/bench_bake.py --write docs/benchmarks.md     # ... and writes the document
    python bench/bench_bake.py --quick                        # a smoke run in seconds

Every figure is the median of repeated runs timed with ``time.perf_counter``. The phase split
calls the stages bake() is built from (read_gltf, build_character, sample_deltas, the mode's
encoder) on their own; "rest" is the median bake() time minus the medians of those stages, i.e.
skin packing, texture assembly, the accuracy measurement (one pass per precision tried) and the
bookkeeping.
"""

from __future__ import annotations

import argparse
import shlex
import statistics
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from _docs import write_sections
from _harness import machine_info, markdown_table, peak_rss_mib, source_state

from bonevat.bake import BakeOptions, BakeResult, bake
from bonevat.encode.bones import ENCODERS
from bonevat.encode.skin import quantize_weights
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.io.gltf_reader import read_gltf
from bonevat.rig import build_character
from bonevat.sample import frame_grid, sample_deltas

REPO = Path(__file__).resolve().parents[1]
ASSET_DIR = REPO / "tests" / "assets"
ASSETS = ("RiggedSimple.glb", "CesiumMan.glb", "Soldier.glb", "RobotExpressive.glb")
PHASES = ("read", "rig", "sample", "encode")
HALF_MAX = float(np.finfo(np.float16).max)

FULL = {"bones": 128, "clips": 100, "frames": 300, "vertices": 1500}
QUICK = {"bones": 32, "clips": 10, "frames": 60, "vertices": 300}
# --quick also runs everything once unless --repeat / --repeat-library say otherwise.


# --------------------------------------------------------------------------------------------
# The synthetic library


@dataclass(frozen=True)
class LibrarySpec:
    """A binary tree of ``bones`` joints, ``clips`` clips of ``frames`` frame intervals at ``fps``
    (so each clip lasts frames / fps seconds) with LINEAR keys every ``key_interval`` seconds, and
    one skinned mesh of ``vertices`` vertices with 4 influences each."""

    bones: int
    clips: int
    frames: int
    vertices: int
    fps: float = 30.0
    key_interval: float = 0.5
    seed: int = 1
    normals: bool = False  # a NORMAL per vertex, pointing away from its main bone

    @property
    def duration(self) -> float:
        return self.frames / self.fps


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(..., 4) xyzw quaternions; axis (..., 3) unit, angle (...,) radians."""
    half = 0.5 * np.asarray(angle)[..., None]
    return np.concatenate([np.sin(half) * axis, np.cos(half)], axis=-1)


def _tree(bones: int) -> tuple[np.ndarray, np.ndarray]:
    """Parents (B,) of a binary tree (bone i hangs below (i - 1) // 2) and local offsets (B, 3)."""
    parents = np.array([-1] + [(i - 1) // 2 for i in range(1, bones)], dtype=np.int64)
    offsets = np.zeros((bones, 3))
    for i in range(1, bones):
        side = -1.0 if i % 2 else 1.0
        offsets[i] = [0.15 * side, 0.3, 0.02 * side]
    return parents, offsets


def _neighbours(parents: np.ndarray, bone: int, count: int) -> list[int]:
    """The ``count`` bones nearest ``bone`` in the tree (breadth-first over parent/child links)."""
    children: dict[int, list[int]] = {}
    for c, p in enumerate(parents):
        children.setdefault(int(p), []).append(c)
    seen, out, queue = {bone}, [], deque([bone])
    while queue and len(out) < count:
        b = queue.popleft()
        links = ([int(parents[b])] if parents[b] >= 0 else []) + children.get(b, [])
        for n in links:
            if n not in seen:
                seen.add(n)
                out.append(n)
                queue.append(n)
    return out[:count]


def library_glb(spec: LibrarySpec) -> bytes:
    """The synthetic library as GLB bytes, built with bonevat's GltfBuilder."""
    rng = np.random.default_rng(spec.seed)
    parents, offsets = _tree(spec.bones)
    world = np.zeros((spec.bones, 3))
    for i in range(1, spec.bones):
        world[i] = world[parents[i]] + offsets[i]

    b = GltfBuilder()
    root = b.node("library")
    nodes: list[int] = []
    for i in range(spec.bones):
        parent = root if parents[i] < 0 else nodes[parents[i]]
        nodes.append(b.node(f"bone{i:03d}", parent, translation=offsets[i]))

    # Mesh: vertices scattered around their main bone, bound to it and its 3 nearest neighbours.
    v = max(3, spec.vertices - spec.vertices % 3)
    main = rng.integers(0, spec.bones, v)
    near = {int(j): _neighbours(parents, int(j), 3) for j in np.unique(main)}
    joints = np.array([[j, *near[int(j)]] for j in main], dtype=np.uint16)
    pos = world[main] + rng.normal(0.0, 0.08, (v, 3))
    weights = np.sort(rng.dirichlet([4.0, 2.0, 1.0, 1.0], v), axis=1)[:, ::-1]
    prim = {
        "attributes": {
            "POSITION": b.accessor(pos, bounds=True, target=34962),
            "JOINTS_0": b.accessor(joints, np.uint16, target=34962),
            "WEIGHTS_0": b.accessor(quantize_weights(weights), np.uint8, normalized=True, target=34962),
        },
        "indices": b.accessor(np.arange(v), np.uint32, target=34963),
    }
    if spec.normals:
        out = pos - world[main]
        prim["attributes"]["NORMAL"] = b.accessor(
            out / np.linalg.norm(out, axis=1, keepdims=True), target=34962
        )
    b.node("body", mesh=b.mesh("body", [prim]), skin=0)
    bind = np.repeat(np.eye(4)[None], spec.bones, 0)
    bind[:, :3, 3] = world
    b.skin(nodes, np.linalg.inv(bind), name="library")

    # Clips: every bone rotates about its own axis by a sine with a whole number of cycles per
    # clip (so each clip loops), the root also sways; keys every key_interval seconds.
    keys = max(2, round(spec.duration / spec.key_interval) + 1)
    t = np.linspace(0.0, spec.duration, keys)
    for c in range(spec.clips):
        axes = rng.normal(size=(spec.bones, 3))
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        amp = rng.uniform(0.1, 0.6, spec.bones)
        cycles = rng.integers(1, 4, spec.bones)
        phase = rng.uniform(0.0, 2 * np.pi, spec.bones)
        angle = amp[:, None] * np.sin(2 * np.pi * cycles[:, None] * t[None] / spec.duration + phase[:, None])
        channels = [
            (nodes[j], "rotation", "LINEAR", t, _axis_angle(axes[j], angle[j])) for j in range(spec.bones)
        ]
        sway = 0.2 * np.sin(2 * np.pi * t / spec.duration)[:, None] * np.array([1.0, 0.0, 0.5])
        channels.append((nodes[0], "translation", "LINEAR", t, sway))
        b.animation(f"clip{c:03d}", channels)
    return b.glb()


# --------------------------------------------------------------------------------------------
# Timing


@dataclass
class Measurement:
    name: str
    result: BakeResult
    times: list[float]
    phases: dict[str, list[float]] = field(default_factory=dict)

    @property
    def median(self) -> float:
        return statistics.median(self.times)

    @property
    def bones(self) -> int:
        return self.result.character.skeleton.count

    @property
    def frames(self) -> int:
        return sum(c.frames for c in self.result.clips)

    @property
    def vertices(self) -> int:
        return sum(m.vertex_count for m in self.result.meshes)

    @property
    def bone_frames_per_s(self) -> float:
        return self.bones * self.frames / self.median

    @property
    def accuracy_passes(self) -> int:
        """How many texture precisions bake() measured (in one pass over the frames): under
        precision auto both float16 and float32, unless float16 overflows."""
        r = self.result
        overflow = bool(np.abs(r.image.astype(np.float64)).max() > HALF_MAX)
        return 2 if r.options.precision == "auto" and not overflow else 1

    def phase_medians(self) -> dict[str, float]:
        out = {k: statistics.median(v) for k, v in self.phases.items()}
        out["rest"] = self.median - sum(out.values())
        return out


def time_bake(path: Path, options: BakeOptions, repeat: int) -> tuple[BakeResult, list[float]]:
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = bake(path, options)
        times.append(time.perf_counter() - t0)
    return result, times


def time_phases(path: Path, options: BakeOptions, repeat: int, expect_frames: int) -> dict[str, list[float]]:
    """Seconds of each stage bake() runs, called on their own, ``repeat`` times each."""
    out: dict[str, list[float]] = {k: [] for k in PHASES}
    encode = ENCODERS[options.mode]
    for _ in range(repeat):
        t0 = time.perf_counter()
        scene = read_gltf(path)
        t1 = time.perf_counter()
        character = build_character(scene, options.tolerances)
        t2 = time.perf_counter()
        pivots = character.skeleton.pivots
        sampling = encoding = 0.0
        frames = 0
        for clip in character.scene.clips:
            grid = frame_grid(clip, options.fps)
            a = time.perf_counter()
            deltas = sample_deltas(character, clip, grid.times)
            b = time.perf_counter()
            encode(deltas, pivots)
            sampling += b - a
            encoding += time.perf_counter() - b
            frames += grid.count
            del deltas
        if frames != expect_frames:
            raise RuntimeError(f"{path.name}: phase run sampled {frames} frames, bake() {expect_frames}")
        for k, dt in zip(PHASES, (t1 - t0, t2 - t1, sampling, encoding), strict=True):
            out[k].append(dt)
    return out


def measure(name: str, path: Path, options: BakeOptions, repeat: int) -> Measurement:
    result, times = time_bake(path, options, repeat)
    m = Measurement(name, result, times)
    m.phases = time_phases(path, options, repeat, m.frames)
    return m


# --------------------------------------------------------------------------------------------
# Reporting


def _s(seconds: float) -> str:
    return f"{seconds:.3f}" if seconds < 10 else f"{seconds:.2f}"


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} minutes"


def _rate(x: float) -> str:
    return f"{x:,.0f}"


def asset_table(ms: list[Measurement]) -> str:
    head = [
        "asset",
        "bones",
        "clips",
        "frames",
        "vertices",
        "median s",
        "min s",
        "max s",
        "bone-frames/s",
        "texture",
        "precision",
        "precisions measured",
    ]
    rows = [
        [
            m.name,
            str(m.bones),
            str(len(m.result.clips)),
            str(m.frames),
            str(m.vertices),
            _s(m.median),
            _s(min(m.times)),
            _s(max(m.times)),
            _rate(m.bone_frames_per_s),
            f"{m.result.layout.width}×{m.result.layout.height}",
            m.result.precision,
            str(m.accuracy_passes),
        ]
        for m in ms
    ]
    return markdown_table(head, rows, right={*range(1, 9), 11})


def library_table(m: Measurement, spec: LibrarySpec, glb_bytes: int, build_s: float) -> str:
    lay = m.result.layout
    head = ["quantity", "value"]
    rows = [
        ["bones (binary tree)", str(m.bones)],
        [
            "clips × frames per clip",
            f"{len(m.result.clips)} × {m.result.clips[0].frames}"
            f" ({spec.duration:g} s at {spec.fps:g} fps, keys every {spec.key_interval:g} s)",
        ],
        ["total frames", f"{m.frames:,}"],
        ["vertices (4 influences each)", f"{m.vertices:,}"],
        ["source .glb", f"{glb_bytes / 2**20:.1f} MiB (built in {build_s:.2f} s, not timed below)"],
        ["texture rows", f"{lay.rows:,}"],
        ["texture width × height", f"{lay.width} × {lay.height}"],
        ["column blocks", str(lay.blocks)],
        ["precision chosen (precisions measured)", f"{m.result.precision} ({m.accuracy_passes})"],
        ["texture bytes", f"{m.result.texture_bytes / 2**20:.1f} MiB"],
        ["bake() runs", str(len(m.times))],
        ["bake() median", f"{_s(m.median)} s (min {_s(min(m.times))}, max {_s(max(m.times))})"],
        ["bone-frames per second", _rate(m.bone_frames_per_s)],
    ]
    return markdown_table(head, rows, right=set())


def phase_table(ms: list[Measurement]) -> str:
    head = [
        "input",
        "read_gltf",
        "build_character",
        "sample_deltas",
        "encode",
        "sample+encode",
        "rest",
        "bake() total",
    ]
    rows = []
    for m in ms:
        p = m.phase_medians()
        cells = [p["read"], p["rig"], p["sample"], p["encode"], p["sample"] + p["encode"], p["rest"]]
        share = [f"{_s(x)} ({100 * x / m.median:.0f}%)" for x in cells]
        rows.append([m.name, *share, _s(m.median)])
    return markdown_table(head, rows)


def _runs(n: int) -> str:
    return f"{n} run" + ("" if n == 1 else "s")


def document(
    command: str,
    assets: list[Measurement],
    skipped: list[str],
    lib: Measurement,
    spec: LibrarySpec,
    glb_bytes: int,
    build_s: float,
    repeat: int,
    repeat_lib: int,
    quick: bool,
    total_s: float,
    source: list[str],
) -> str:
    quick_sizes = ", ".join(f"{k} {v}" for k, v in QUICK.items())
    parts = [
        "# Bake benchmarks",
        "",
        "Wall time of `bonevat.bake.bake(path, BakeOptions(fps=30.0))` (default options but every clip at "
        "30 fps, as before rates were chosen per clip (docs/frame-rates.md): mode `lbs`, "
        "all clips, precision `auto`, max size 8192), from reading the source file to the finished "
        "`BakeResult` in memory; writing the outputs (`bonevat.output.write_bake`) is not included. "
        "Bone-frames per second is bones × total sampled frames / median wall time.",
        "",
        "Peak memory of `bonevat bake` and `bonevat verify` against clip length is measured apart, "
        "in fresh processes: [memory-scaling.md](memory-scaling.md) (`bench/bench_memory.py`).",
        "",
        "Measured on:",
        "",
        *machine_info(),
        *source,
        "",
        "The machine is a shared 2-core virtual machine, so timings are noisy: every figure is the "
        "median of repeated runs (`time.perf_counter`), with the fastest and slowest run shown where "
        "it helps. The first run of a session also pays for lazy imports (pygltflib, tqdm); the "
        "median hides it.",
        "",
    ]
    if quick:
        parts += ["**This is a `--quick` smoke run with a reduced library, not the reference run.**", ""]
    parts += [f"## Sample assets ({_runs(repeat)} each)", ""]
    if assets:
        parts += [asset_table(assets), ""]
        parts += [
            "Vertices are those bonevat encodes (every skinned and rigidly attached mesh), "
            "precisions measured how many texture precisions bake() measured the vertex error of, in one "
            "pass over the frames (2: precision `auto` measures float16 and float32 and keeps float16 "
            "only within tolerance), "
            "frames the sum over clips of round(duration × 30) + 1.",
            "",
        ]
    for note in skipped:
        parts += [f"- {note}", ""]
    parts += [
        f"## Synthetic library ({_runs(repeat_lib)})",
        "",
        f"A glTF built in code with `bonevat.io.gltf_builder.GltfBuilder` (see `library_glb` in the "
        f"script): {spec.bones} joints in a binary tree (joint i below joint (i − 1) // 2), {spec.clips} "
        f"clips of {spec.duration:g} s each with a LINEAR rotation channel on every joint plus a root "
        f"translation channel, keyed every {spec.key_interval:g} s, and one skinned mesh whose "
        f"vertices each have 4 influences (a joint and its three nearest neighbours in the tree, "
        f"UNORM8 weights). bonevat samples both ends of a clip, so a clip of {spec.frames} frame "
        f"intervals gives {spec.frames + 1} frames.",
        "",
        library_table(lib, spec, glb_bytes, build_s),
        "",
        "## Where the time goes (medians, seconds and share of the bake() median)",
        "",
        "Each stage of the bake called on its own, the same number of runs as the bake() timing: "
        "`read_gltf` (parse the file into a Scene), `build_character` (skeleton and bound meshes), "
        "`sample_deltas` (pose every clip at every frame: G_j(t) · IBM_j) and `encode_lbs` "
        "(translation + quaternion texels, polar decomposition per bone and frame). `rest` is the "
        "bake() median minus those four: influence packing, texture planning and assembly, the "
        "accuracy measurement (every vertex skinned at every frame exactly, as the mode's texels, and "
        "as each candidate precision decodes them; under `auto` float16 and float32 in the same pass) "
        "and the remaining bookkeeping. A stage's median and the bake() median come from different "
        "runs, so `rest` carries their noise.",
        "",
        phase_table([*assets, lib]),
        "",
        "## Regenerate",
        "",
        "From the repository root (the assets are read from `tests/assets/`; a missing folder "
        "skips them with a note):",
        "",
        "```sh",
        command,
        "```",
        "",
        f"This run took {_duration(total_s)} in all, including building the library and the phase "
        f"runs; the process peaked at {peak_rss_mib():,.0f} MiB resident. `--quick` shrinks the "
        f"library ({quick_sizes}) and runs everything once, for a smoke run; `--bones`, `--clips`, "
        "`--frames`, `--vertices`, `--repeat` and `--repeat-library` set the sizes and run counts.",
        "",
    ]
    return "\n".join(parts)


# --------------------------------------------------------------------------------------------


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=None, help="bake() runs per sample asset (default 5)")
    p.add_argument(
        "--repeat-library", type=int, default=None, help="bake() runs of the synthetic library (default 3)"
    )
    p.add_argument("--bones", type=int, default=None, help=f"library joints (default {FULL['bones']})")
    p.add_argument("--clips", type=int, default=None, help=f"library clips (default {FULL['clips']})")
    p.add_argument(
        "--frames",
        type=int,
        default=None,
        help=f"frame intervals per clip at --fps (default {FULL['frames']})",
    )
    p.add_argument(
        "--vertices", type=int, default=None, help=f"library vertices (default {FULL['vertices']})"
    )
    p.add_argument(
        "--fps",
        type=float,
        default=30.0,
        help="rate --frames counts in: a clip lasts frames / fps seconds (default 30; "
        "the bake itself always samples at BakeOptions' 30 fps)",
    )
    p.add_argument(
        "--key-interval", type=float, default=0.5, help="seconds between library keyframes (default 0.5)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="smoke run: " + ", ".join(f"{k} {v}" for k, v in QUICK.items()) + ", 1 run each",
    )
    p.add_argument(
        "--assets",
        type=Path,
        default=ASSET_DIR,
        help="folder of the sample .glb files (default tests/assets)",
    )
    p.add_argument("--no-assets", action="store_true", help="skip the sample assets")
    p.add_argument("--write", type=Path, default=None, help="write the Markdown document here")
    args = p.parse_args(argv)
    base = QUICK if args.quick else FULL
    for k, v in base.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    if args.repeat is None:
        args.repeat = 1 if args.quick else 5
    if args.repeat_library is None:
        args.repeat_library = 1 if args.quick else 3
    if args.repeat < 1 or args.repeat_library < 1:
        p.error("--repeat and --repeat-library must be at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    source_line, digest = source_state()
    options = BakeOptions(fps=30.0)  # every clip at 30 fps, as before rates were chosen per clip
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731

    assets: list[Measurement] = []
    skipped: list[str] = []
    if args.no_assets:
        skipped.append("Sample assets skipped (`--no-assets`).")
    elif not args.assets.is_dir():
        skipped.append(f"Sample assets skipped: folder `{args.assets}` not found.")
    else:
        for name in ASSETS:
            path = args.assets / name
            if not path.exists():
                skipped.append(f"`{name}` skipped: not found in `{args.assets}`.")
                continue
            log(f"bake {name} × {args.repeat} ...")
            assets.append(measure(Path(name).stem, path, options, args.repeat))
            log(f"  median {assets[-1].median:.3f} s")
    for note in skipped:
        log(note)

    spec = LibrarySpec(args.bones, args.clips, args.frames, args.vertices, args.fps, args.key_interval)
    log(
        f"build library: {spec.bones} bones, {spec.clips} clips × {spec.frames} frames, "
        f"{spec.vertices} vertices"
    )
    t0 = time.perf_counter()
    glb = library_glb(spec)
    build_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="bonevat-bench-") as tmp:
        path = Path(tmp) / "library.glb"
        path.write_bytes(glb)
        log(f"bake library × {args.repeat_library} ({len(glb) / 2**20:.1f} MiB) ...")
        lib = measure("library", path, options, args.repeat_library)
    log(f"  median {lib.median:.2f} s")
    total_s = time.perf_counter() - start
    source = [f"- source: {source_line}"]
    if source_state()[1] != digest:
        source.append(
            "- note: files under src/ changed while this ran; the figures are for the modules the "
            "process imported at its start (the digest above)"
        )
        log(source[-1][2:])

    command = "python bench/bench_bake.py" + "".join(
        " " + shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)
    )
    print("## Sample assets\n")
    print(asset_table(assets) if assets else "(none)")
    print("\n## Synthetic library\n")
    print(library_table(lib, spec, len(glb), build_s))
    print("\n## Phases (median seconds, share of bake())\n")
    print(phase_table([*assets, lib]))
    print(
        "\n"
        + "\n".join([*machine_info(), *source])
        + f"\n- peak RSS {peak_rss_mib():.0f} MiB; total {total_s:.0f} s"
    )
    if args.write:
        text = document(
            command,
            assets,
            skipped,
            lib,
            spec,
            len(glb),
            build_s,
            args.repeat,
            args.repeat_library,
            args.quick,
            total_s,
            source,
        )
        write_sections(args.write, text)  # the sections other benches wrote there stay
        log(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
