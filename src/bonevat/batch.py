"""``bonevat batch``: bake a library of skeletons from a TOML manifest, in parallel, skipping what is
up to date.

```toml
[defaults]                 # any bake option: mode, fps, precision, max_size, rebind, clips
output_dir = "out"         # where items without an output go (relative to the manifest)
fps = 30

[[skeleton]]
name = "soldier"
sources = ["chars/soldier_*.glb", "clips/soldier/*.glb"]   # meshes and animation files, globbed
output = "out/soldier"     # optional: output_dir/name
clips = ["Run", "Walk"]    # optional, and any other option for this item
```

Each item is one bake (:func:`bonevat.bake.bake` of all its sources) run by a local process pool
(``--jobs``) or by a Dask cluster (``--executor dask --scheduler ADDRESS``). An item is up to date
when its output's ``build_hash`` (bonevat version, options, every source's SHA-256) matches.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from bonevat import __version__
from bonevat.errors import InputError
from bonevat.io.metadata import SCHEMA

OPTION_KEYS = {"mode", "fps", "clips", "precision", "max_size", "rebind", "weight_bits", "lods", "lod_lock"}


@dataclass(frozen=True)
class Item:
    name: str
    sources: tuple[str, ...]
    output: str
    options: dict = field(default_factory=dict)

    def build_hash(self) -> str:
        """Content hash of everything the bake depends on (an output of another schema is stale)."""
        h = hashlib.sha256(f"bonevat {__version__} {SCHEMA}\n".encode())
        h.update(json.dumps(self.options, sort_keys=True).encode())
        for src in self.sources:
            h.update(hashlib.sha256(Path(src).read_bytes()).digest())
        return h.hexdigest()


def read_manifest(path: str | Path) -> list[Item]:
    """Items of a manifest, paths resolved against its folder. InputError names what is wrong."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file not found")
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"is not valid TOML ({exc})") from None
    base = path.parent
    defaults = dict(doc.get("defaults", {}))
    out_dir = base / defaults.pop("output_dir", "out")
    unknown = set(defaults) - OPTION_KEYS
    if unknown:
        raise InputError(path, f"unknown option(s) in [defaults]: {', '.join(sorted(unknown))}")
    skeletons = doc.get("skeleton", [])
    if not skeletons:
        raise InputError(path, "has no [[skeleton]] items")
    items, names = [], set()
    for k, entry in enumerate(skeletons):
        name = entry.get("name") or f"skeleton{k}"
        if name in names:
            raise InputError(path, f"two items are named '{name}'")
        names.add(name)
        patterns = entry.get("sources") or []
        if isinstance(patterns, str):
            patterns = [patterns]
        sources = []
        for pattern in patterns:
            matched = sorted(glob.glob(str(base / pattern)))
            if not matched:
                raise InputError(path, f"item '{name}': no file matches '{pattern}'")
            sources += [m for m in matched if m not in sources]
        if not sources:
            raise InputError(path, f"item '{name}' has no sources")
        options = {**defaults, **{k: v for k, v in entry.items() if k in OPTION_KEYS}}
        extra = set(entry) - OPTION_KEYS - {"name", "sources", "output"}
        if extra:
            raise InputError(path, f"item '{name}': unknown key(s) {', '.join(sorted(extra))}")
        output = str(base / entry["output"]) if "output" in entry else str(out_dir / name)
        items.append(Item(name, tuple(sources), output, options))
    return items


@dataclass
class Outcome:
    name: str
    status: str  # baked | up to date | failed
    seconds: float = 0.0
    message: str = ""
    summary: dict = field(default_factory=dict)


def run_item(item: Item) -> Outcome:
    """Bake one item unless its output is up to date. Never raises for bad input: it reports it."""
    from bonevat.bake import BakeOptions, bake
    from bonevat.output import METADATA_FILE, write_bake

    t0 = time.perf_counter()
    try:
        digest = item.build_hash()
        meta_path = Path(item.output) / METADATA_FILE
        if meta_path.exists():
            try:
                old = json.loads(meta_path.read_text())
            except json.JSONDecodeError:
                old = {}
            if old.get("build_hash") == digest:
                return Outcome(item.name, "up to date", summary=_summary(old))
        opts = dict(item.options)
        if "clips" in opts:
            opts["clips"] = tuple(opts["clips"])
        if "lods" in opts:  # a TOML array of fractions, or one number
            lods = opts["lods"]
            opts["lods"] = tuple(lods) if isinstance(lods, list) else (lods,)
        result = bake(list(item.sources), BakeOptions(name=item.name, **opts))
        out = write_bake(result, item.output, build_hash=digest)
        meta = json.loads((out / METADATA_FILE).read_text())
        return Outcome(item.name, "baked", time.perf_counter() - t0, summary=_summary(meta))
    except InputError as exc:
        return Outcome(item.name, "failed", time.perf_counter() - t0, str(exc))
    except (OSError, TypeError, ValueError) as exc:
        return Outcome(item.name, "failed", time.perf_counter() - t0, f"{item.name}: {exc}")


def _summary(meta: dict) -> dict:
    return {
        "bones": len(meta.get("bones", [])),
        "clips": len(meta.get("clips", [])),
        "frames": sum(c["frames"] for c in meta.get("clips", [])),
        "meshes": len(meta.get("meshes", {}).get("items", [])),
        "texture_bytes": meta.get("memory", {}).get("texture_bytes", 0),
        "vertex_vat_bytes": meta.get("memory", {}).get("vertex_vat_bytes", 0),
    }


def worker_blas_threads(jobs: int, cores: int | None = None) -> int:
    """BLAS threads for each of ``jobs`` workers so that together they use the machine's cores
    once: more than that and the workers' BLAS thread pools contend for the cores, which costs
    a multithreaded OpenBLAS far more than the threads gain (docs/benchmarks.md, batch section)."""
    return max(1, (cores or os.cpu_count() or 1) // max(jobs, 1))


def _limit_blas(threads: int) -> None:
    """A pool worker's initializer: its BLAS and OpenMP pools at ``threads`` for its life."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(threads)


def run_batch(
    items: list[Item],
    jobs: int = 1,
    executor: str = "local",
    scheduler: str | None = None,
    progress=None,
    blas_threads: int | None = None,
) -> list[Outcome]:
    """Every item through a process pool (``jobs`` workers) or a Dask cluster at ``scheduler``.

    blas_threads : BLAS threads of each local worker (None: :func:`worker_blas_threads`; 0: left
    as the libraries set them, every worker with a pool the size of the machine)."""
    if executor == "dask":
        if not scheduler:
            raise InputError("--scheduler", "the dask executor needs a scheduler address")
        try:
            from distributed import Client, as_completed
        except ImportError:
            raise InputError("--executor dask", "needs Dask", "pip install 'bonevat[dask]'") from None
        with Client(scheduler) as client:
            futures = {client.submit(run_item, item, pure=False): item for item in items}
            done = {}
            for future in as_completed(futures):
                done[futures[future].name] = future.result()
                if progress:
                    progress(1)
        return [done[i.name] for i in items]
    if executor != "local":
        raise InputError("--executor", f"unknown executor '{executor}'", "use local or dask")
    if jobs <= 1:
        outcomes = []
        for item in items:
            outcomes.append(run_item(item))
            if progress:
                progress(1)
        return outcomes
    threads = worker_blas_threads(jobs) if blas_threads is None else blas_threads
    limit = {"initializer": _limit_blas, "initargs": (threads,)} if threads else {}
    with ProcessPoolExecutor(max_workers=jobs, **limit) as pool:
        outcomes = []
        for outcome in pool.map(run_item, items):
            outcomes.append(outcome)
            if progress:
                progress(1)
        return outcomes


def batch_table(outcomes: list[Outcome]) -> str:
    cols = ("item", "status", "bones", "clips", "frames", "meshes", "texture B", "s")
    row = "{:<20} {:<11} {:>5} {:>5} {:>6} {:>6} {:>12} {:>7}"
    lines = [row.format(*cols)]
    for o in outcomes:
        s = o.summary
        figures = [s.get(k, "") for k in ("bones", "clips", "frames", "meshes", "texture_bytes")]
        lines.append(row.format(o.name[:20], o.status, *figures, f"{o.seconds:.2f}"))
    for o in outcomes:
        if o.status == "failed":
            lines.append(f"failed: {o.message}")
    return "\n".join(lines)
