"""No USD file makes bonevat read outside its folder, and no USD file crashes or hangs it.

Each hostile file below is built here (``pxr``, .usda text, .usdz archives) around a *canary*: a
USD layer or package in a folder beside the source's. The folder is watched with inotify
(``IN_OPEN | IN_ACCESS``), which the kernel raises for an open by any process, the USD worker's
C++ code included, so a read the Python audit hook of the glTF fuzz tests could not see is seen
here. For every route the same file is first opened by plain USD in this process, which must
touch the canary (the route is real, and the watch sees it); ``bonevat bake`` must then exit 2
with one line naming the file, write nothing, and the canary must see no open at all.

The crash and hang cases (deep nesting, bytes that are not UTF-8, a damaged crate read lazily, a
FIFO or a device node among the layers, a layer missing from a .usdz) must each end in one line
and exit 2 within a time limit, with nothing written.

Under CI=true these run on the Landlock path (:func:`bonevat.io.usd_open.containment`); a
kernel without it fails the tests there instead of skipping them.
"""

from __future__ import annotations

import importlib.util
import os
import re
import struct
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import need_tool
from usd_rigs import box_rig

from bonevat.cli import main

need_tool(importlib.util.find_spec("pxr") is not None, "Pixar's usd-core (pxr)")
import pxr.Sdf  # noqa: E402
import pxr.Tf  # noqa: E402
import pxr.Usd  # noqa: E402
import pxr.Vt  # noqa: E402

#: Seconds a refused file may take: a worker start (Python, numpy and USD imported) on a busy
#: 2-core machine is 1-3 s; a FIFO that blocked the read would never end.
PROMPT = 60.0

CANARY_LAYER = """#usda 1.0
def SkelAnimation "Clip"
{
    uniform token[] joints = ["root", "root/tip"]
    float3[] translations.timeSamples = { 0: [(9, 9, 9), (9, 9, 9)], 24: [(9, 9, 9), (9, 9, 9)] }
}
"""


@pytest.fixture
def contained():
    """The Landlock path is the one under test."""
    from bonevat.io.usd_open import containment

    need_tool(sys.platform.startswith("linux"), "Linux (Landlock, inotify)")
    need_tool(containment() == "landlock", "Landlock in this kernel")


class Watch:
    """inotify on one folder: the names opened or read there since the last :meth:`take`."""

    def __init__(self, folder: Path):
        need_tool(importlib.util.find_spec("inotify_simple") is not None, "inotify_simple (test extra)")
        import inotify_simple

        self._flags = inotify_simple.flags
        self._fd = inotify_simple.INotify()
        self._fd.add_watch(str(folder), self._flags.OPEN | self._flags.ACCESS)

    def take(self) -> list[str]:
        return [e.name or "." for e in self._fd.read(timeout=0)]

    def close(self):
        self._fd.close()


@pytest.fixture
def world(tmp_path, contained):
    """(src, outside, watch): the source's folder, a folder beside it holding the canaries, and
    the watch on that folder."""
    src, outside = tmp_path / "src", tmp_path / "outside"
    src.mkdir()
    outside.mkdir()
    watch = Watch(outside)
    yield src, outside, watch
    watch.close()


def _layer(path: Path, sublayers: list[str], body: str = "") -> Path:
    subs = ", ".join(f"@{s}@" for s in sublayers)
    path.write_text(f"#usda 1.0\n(\n    subLayers = [{subs}]\n)\n{body}")
    return path


def _usdz(path: Path, files: dict[str, bytes]) -> Path:
    """A .usdz of ``files`` (the first is its root layer), written by USD's own zip writer."""
    staging = path.parent / f".{path.name}.files"
    staging.mkdir()
    writer = pxr.Sdf.ZipFileWriter.CreateNew(str(path))
    for name, data in files.items():
        (staging / name).write_bytes(data)
        writer.AddFile(str(staging / name), name)
    writer.Save()
    for name in files:
        (staging / name).unlink()
    staging.rmdir()
    return path


def _box(folder: Path) -> bytes:
    return box_rig(folder / "box.usda").read_bytes()


def _plain_usd_touch(path: Path) -> None:
    """Open ``path`` with USD as any pxr program would, and read every attribute's values (which
    opens value clips)."""
    stage = pxr.Usd.Stage.Open(str(path))
    for prim in stage.Traverse():
        for attr in prim.GetAttributes():
            for t in [*attr.GetTimeSamples(), pxr.Usd.TimeCode.Default()]:
                attr.Get(t)


# --- the routes ---------------------------------------------------------------------------------


def usdz_absolute_sublayer(src, outside):
    """A layer inside a .usdz sublayers an absolute path."""
    canary = outside / "canary.usda"
    canary.write_text(CANARY_LAYER)
    box = _box(src)
    root = f"#usda 1.0\n(\n    subLayers = [@./box.usda@, @{canary}@]\n)\n".encode()
    return _usdz(src / "rig.usdz", {"root.usda": root, "box.usda": box})


def bracket_folder(src, outside):
    """A ``[`` in the source's folder name, and a nested layer sublayering an absolute path."""
    canary = outside / "canary.usda"
    canary.write_text(CANARY_LAYER)
    folder = src / "take[1]"
    folder.mkdir()
    _box(folder)
    _layer(folder / "mid.usda", [str(canary)])
    return _layer(folder / "rig.usda", ["./box.usda", "./mid.usda"])


def bracket_symlink(src, outside):
    """A layer named ``a[b].usda`` sublayers a symlink that points outside."""
    canary = outside / "canary.usda"
    canary.write_text(CANARY_LAYER)
    _box(src)
    (src / "link.usda").symlink_to(canary)
    return _layer(src / "a[b].usda", ["./box.usda", "./link.usda"])


def decoy_package(src, outside):
    """A sublayer ``./pkg.usdz[root.usda]``, a regular file of that literal name beside it, and
    ``pkg.usdz`` a symlink to a package outside."""
    canary = _usdz(outside / "pkg.usdz", {"root.usda": CANARY_LAYER.encode()})
    _box(src)
    (src / "pkg.usdz[root.usda]").write_text("#usda 1.0\n")
    (src / "pkg.usdz").symlink_to(canary)
    return _layer(src / "rig.usda", ["./box.usda", "./pkg.usdz[root.usda]"])


def search_path_from_cwd(src, outside):
    """A .usdz sublayers ``@canary.usda@`` (no ``./``), which USD looks up from the working
    directory: the test runs in the canary's folder."""
    (outside / "canary.usda").write_text(CANARY_LAYER)
    box = _box(src)
    root = b"#usda 1.0\n(\n    subLayers = [@./box.usda@, @canary.usda@]\n)\n"
    return _usdz(src / "rig.usdz", {"root.usda": root, "box.usda": box})


def _clipped(src, **clips) -> Path:
    box_rig(src / "box.usda")
    stage = pxr.Usd.Stage.Open(str(src / "box.usda"))
    api = pxr.Usd.ClipsAPI(stage.GetPrimAtPath("/Rig/Bend"))
    api.SetClipPrimPath("/Clip")
    for name, value in clips.items():
        getattr(api, f"SetClip{name}")(value)
    out = src / "rig.usda"
    stage.GetRootLayer().Export(str(out))
    (src / "box.usda").unlink()
    return out


def clip_asset_paths(src, outside):
    """A SkelAnimation's value clips (``assetPaths``) name a layer outside."""
    canary = outside / "canary.usda"
    canary.write_text(CANARY_LAYER)
    Vt, Sdf = pxr.Vt, pxr.Sdf
    return _clipped(
        src,
        AssetPaths=Sdf.AssetPathArray([Sdf.AssetPath(str(canary))]),
        Active=Vt.Vec2dArray([(0, 0)]),
        Times=Vt.Vec2dArray([(0, 0), (24, 24)]),
    )


def clip_manifest(src, outside):
    """Value clips inside the folder whose ``manifestAssetPath`` is outside."""
    canary = outside / "manifest.usda"
    canary.write_text(CANARY_LAYER)
    (src / "clip.usda").write_text(CANARY_LAYER)
    Vt, Sdf = pxr.Vt, pxr.Sdf
    return _clipped(
        src,
        AssetPaths=Sdf.AssetPathArray([Sdf.AssetPath("./clip.usda")]),
        ManifestAssetPath=Sdf.AssetPath(str(canary)),
        Active=Vt.Vec2dArray([(0, 0)]),
        Times=Vt.Vec2dArray([(0, 0), (24, 24)]),
    )


def clip_template(src, outside):
    """Value clips by ``templateAssetPath``, the template outside."""
    (outside / "clip.0.usda").write_text(CANARY_LAYER)
    return _clipped(
        src,
        TemplateAssetPath=str(outside / "clip.#.usda"),
        TemplateStartTime=0.0,
        TemplateEndTime=0.0,
        TemplateStride=1.0,
    )


ROUTES = {
    f.__name__: f
    for f in (
        usdz_absolute_sublayer,
        bracket_folder,
        bracket_symlink,
        decoy_package,
        search_path_from_cwd,
        clip_asset_paths,
        clip_manifest,
        clip_template,
    )
}


def _bake_refused(src: Path, out: Path, capsys, limit: float = PROMPT) -> str:
    """Bake ``src``: exit 2, one line naming it, nothing written, within ``limit``; the line."""
    capsys.readouterr()
    start = time.perf_counter()
    code = main(["bake", str(src), "-o", str(out)])
    elapsed = time.perf_counter() - start
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert src.name in lines[0], lines[0]
    assert not out.exists()
    assert elapsed < limit, elapsed
    return lines[0]


@pytest.mark.parametrize("route", sorted(ROUTES))
def test_no_route_reads_outside_the_folder(world, tmp_path, monkeypatch, capsys, route):
    src, outside, watch = world
    monkeypatch.chdir(outside)  # the working directory is where a search path would look
    source = ROUTES[route](src, outside)
    watch.take()
    line = _bake_refused(source, tmp_path / "bake", capsys)
    assert watch.take() == [], f"{route}: bonevat opened the canary ({line})"
    _plain_usd_touch(source)
    assert watch.take(), f"{route}: plain USD does not reach the canary; the case proves nothing"


# --- crashes and hangs --------------------------------------------------------------------------


def deep_nesting(folder: Path) -> Path:
    """20,000 nested prims: USD's recursive reading overflows its stack."""
    n = 20_000
    path = folder / "deep.usda"
    path.write_text("#usda 1.0\n" + 'def "a" {\n' * n + "}\n" * n)
    return path


def name_not_utf8(folder: Path) -> Path:
    """A prim name with byte 0xFF: USD's parse error about it is not UTF-8."""
    path = folder / "name.usda"
    path.write_bytes(b'#usda 1.0\ndef Xform "a\xffb" {}\n')
    return path


def damaged_crate(folder: Path) -> Path:
    """A .usdc whose points array claims 2^40 elements: the layer opens (crate values are read
    lazily), the read of the points fails."""
    box_rig(folder / "box.usda")
    stage = pxr.Usd.Stage.Open(str(folder / "box.usda"))
    points = np.array(stage.GetPrimAtPath("/Rig/Box").GetAttribute("points").Get(), np.float32)
    path = folder / "damaged.usdc"
    stage.GetRootLayer().Export(str(path))
    data = bytearray(path.read_bytes())
    at = data.find(points.tobytes())
    assert at >= 8 and struct.unpack_from("<Q", data, at - 8)[0] == len(points), "crate layout changed"
    struct.pack_into("<Q", data, at - 8, 2**40)
    path.write_bytes(bytes(data))
    (folder / "box.usda").unlink()
    return path


def fifo_sublayer(folder: Path) -> Path:
    """A sublayer that is a FIFO no one writes, named from a layer with a bracketed name (which
    bonevat's own walk of the dependencies took for a package path): opening it would block
    forever; under Landlock it is not among the files the worker may open."""
    _box(folder)
    os.mkfifo(folder / "pipe.usda")
    return _layer(folder / "a[b].usda", ["./box.usda", "./pipe.usda"])


def device_sublayer(folder: Path) -> Path:
    """A sublayer that is a character device node (/dev/zero's numbers), named from a layer with
    a bracketed name: reading it would never end. Making the node needs CAP_MKNOD."""
    import stat

    _box(folder)
    try:
        os.mknod(folder / "zero.usda", 0o600 | stat.S_IFCHR, os.makedev(1, 5))
    except PermissionError:
        pytest.skip("making a device node needs CAP_MKNOD")
    return _layer(folder / "a[b].usda", ["./box.usda", "./zero.usda"])


def usdz_missing_layer(folder: Path) -> Path:
    """A .usdz whose root layer sublayers a layer the package lacks."""
    box = _box(folder)
    root = b"#usda 1.0\n(\n    subLayers = [@./box.usda@, @./gone.usda@]\n)\n"
    return _usdz(folder / "rig.usdz", {"root.usda": root, "box.usda": box})


BROKEN = {
    "deep_nesting": (deep_nesting, r"USD crashed reading it \(SIGSEGV\)"),
    "name_not_utf8": (name_not_utf8, r"not a readable USD file"),
    "damaged_crate": (damaged_crate, r"not a readable USD file \(.*out-of-bounds"),
    "fifo_sublayer": (fifo_sublayer, r"does not compose: Could not load sublayer @.*pipe\.usda@"),
    "device_sublayer": (device_sublayer, r"does not compose: Could not load sublayer @.*zero\.usda@"),
    "usdz_missing_layer": (usdz_missing_layer, r"does not compose: Could not load sublayer @.*gone\.usda"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_crash_hang_and_missing_layer_are_one_line(contained, tmp_path, capsys, case):
    make, pattern = BROKEN[case]
    folder = tmp_path / "src"
    folder.mkdir()
    line = _bake_refused(make(folder), tmp_path / "bake", capsys)
    assert re.search(pattern, line), line


def test_a_hang_ends_at_the_time_limit(tmp_path, capsys, monkeypatch):
    """Without Landlock (``BONEVAT_USD_CONTAIN=none``, as on a kernel without it) a FIFO reached
    through a bracketed name blocks USD; the worker is ended at ``BONEVAT_USD_TIMEOUT``."""
    need_tool(sys.platform.startswith("linux"), "Linux (FIFOs)")
    monkeypatch.setenv("BONEVAT_USD_CONTAIN", "none")
    monkeypatch.setenv("BONEVAT_USD_TIMEOUT", "5")
    folder = tmp_path / "src"
    folder.mkdir()
    _box(folder)
    os.mkfifo(folder / "pipe.usda")
    source = _layer(folder / "a[b].usda", ["./box.usda", "./pipe.usda"])
    line = _bake_refused(source, tmp_path / "bake", capsys, limit=5 + PROMPT)
    assert "did not finish reading it within 5 s" in line, line


def test_the_reply_admits_only_model_classes_and_arrays():
    """The parent unpickles the worker's reply with only bonevat's model classes and numpy's
    array reconstruction allowed: a reply naming any other callable is refused, not run."""
    import pickle

    from bonevat.io.usd_open import load_reply
    from bonevat.model import Skin

    skin = Skin("s", np.arange(3), np.eye(4)[None].repeat(3, 0))
    back = load_reply(pickle.dumps(("ok", skin), protocol=pickle.HIGHEST_PROTOCOL))[1]
    assert back.name == "s" and np.array_equal(back.inverse_binds, skin.inverse_binds)
    with pytest.raises(pickle.UnpicklingError, match=r"posix\.system"):
        load_reply(pickle.dumps(("ok", os.system)))


def test_a_repeated_read_is_answered_again_only_while_the_layers_are_unchanged(
    contained, tmp_path, monkeypatch
):
    """A second read of the same files is a copy of the first reply (no worker starts); once a
    layer below the folder changes, the worker reads it anew."""
    import subprocess

    from bonevat.io.usd_reader import read_usd

    box = box_rig(tmp_path / "box.usda")
    root = _layer(tmp_path / "rig.usda", ["./box.usda"])
    first = read_usd(root)
    real_run = subprocess.run
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: pytest.fail("a worker started"))
    again = read_usd(root)
    assert again is not first and again.clips[0].name == first.clips[0].name == "Bend"
    monkeypatch.setattr(subprocess, "run", real_run)
    box.write_text(box.read_text().replace('def SkelAnimation "Bend"', 'def SkelAnimation "Twist"'))
    box.write_text(box.read_text().replace("</Rig/Bend>", "</Rig/Twist>"))
    assert read_usd(root).clips[0].name == "Twist"


def test_what_usd_prints_itself_never_reaches_the_terminal(contained, tmp_path, capfd, monkeypatch):
    """USD writes some text straight to the process's stdout or stderr, past any diagnostic
    delegate (its debug output, ``posix_madvise`` failures): in the worker that lands in a pipe
    bonevat keeps. With ``TF_DEBUG=SDF_LAYER`` a plain USD open prints; the bake prints only its
    one line."""
    folder = tmp_path / "src"
    folder.mkdir()
    source = damaged_crate(folder)
    capfd.readouterr()
    pxr.Tf.Debug.SetDebugSymbolsByName("SDF_LAYER", True)
    try:
        pxr.Sdf.Layer.OpenAsAnonymous(str(source))
    finally:
        pxr.Tf.Debug.SetDebugSymbolsByName("SDF_LAYER", False)
    assert capfd.readouterr().out.strip(), "USD printed nothing itself; the case proves nothing"
    monkeypatch.setenv("TF_DEBUG", "SDF_LAYER")
    code = main(["bake", str(source), "-o", str(tmp_path / "bake")])
    out, err = capfd.readouterr()
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, (out, err)


LANDLOCK_PROBE = """
import errno, json, os, sys
from bonevat.io import landlock
given, other, link, fifo, new = sys.argv[1:]
landlock.restrict_to_files([given])
out = {}
for name, path, flags in [("given", given, os.O_RDONLY), ("other", other, os.O_RDONLY),
                          ("link", link, os.O_RDONLY), ("fifo", fifo, os.O_RDONLY),
                          ("write", given, os.O_WRONLY), ("create", new, os.O_WRONLY | os.O_CREAT)]:
    try:
        os.close(os.open(path, flags))
        out[name] = "opened"
    except OSError as exc:
        out[name] = errno.errorcode[exc.errno]
print(json.dumps(out))
"""


def test_landlock_lets_the_process_open_only_the_given_files(contained, tmp_path):
    """:func:`bonevat.io.landlock.restrict_to_files` alone, in a child process: the given file
    opens for reading (also through a symlink), its sibling does not, a FIFO beside it is refused
    at once instead of blocking, and nothing opens for writing or is created."""
    import json
    import subprocess

    given, other = tmp_path / "given.usda", tmp_path / "other.usda"
    given.write_text("#usda 1.0\n")
    other.write_text("#usda 1.0\n")
    (tmp_path / "link.usda").symlink_to(given)
    os.mkfifo(tmp_path / "pipe.usda")
    names = ["given.usda", "other.usda", "link.usda", "pipe.usda", "new.usda"]
    proc = subprocess.run(
        [sys.executable, "-c", LANDLOCK_PROBE, *(str(tmp_path / n) for n in names)],
        capture_output=True,
        text=True,
        timeout=PROMPT,
        check=True,
    )
    assert json.loads(proc.stdout) == {
        "given": "opened",
        "other": "EACCES",
        "link": "opened",
        "fifo": "EACCES",
        "write": "EACCES",
        "create": "EACCES",
    }
    assert not (tmp_path / "new.usda").exists()


def _same(x, y) -> bool:
    import dataclasses

    if dataclasses.is_dataclass(x):
        fields = dataclasses.fields(x)
        return type(x) is type(y) and all(_same(getattr(x, f.name), getattr(y, f.name)) for f in fields)
    if isinstance(x, np.ndarray):
        return isinstance(y, np.ndarray) and x.dtype == y.dtype and np.array_equal(x, y)
    if isinstance(x, (list, tuple)):
        return type(x) is type(y) and len(x) == len(y) and all(map(_same, x, y))
    if isinstance(x, dict):
        return x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x)
    return type(x) is type(y) and x == y


def test_the_worker_hands_back_the_scene_read_in_process_bit_for_bit(contained, tmp_path):
    """The confined worker changes where the file is read, not what is read: its Scene is the
    in-process reading's, every array of the same dtype and bits."""
    from bonevat.io.usd_reader import read_usd, read_usd_here

    source = box_rig(tmp_path / "box.usda")
    assert _same(read_usd(source), read_usd_here(source))
