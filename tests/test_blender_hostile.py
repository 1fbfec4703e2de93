"""Malformed, truncated and hostile FBX and .blend files through Blender's importer in its subprocess.

Each must end as one stderr line naming the file, exit status 2, nothing written (no output folder,
nothing left in TMPDIR, a crashed Blender's temporary folder included), within the time limit; no
file outside the source's folder is opened (inotify on the folder beside it) and no script inside
a .blend runs. The command runs as a user runs it, under the fuzz oracle (tests/fuzz/oracle.py
``run_cli``), which checks all of that at once.

The files with damage in them are derived, without Blender, from the FBX and .blend seeds Blender
writes once for the fuzz campaigns (tests/fuzz/seeds.py): each Blender start costs seconds, so the
cases are few, one per way of failing; one of them, found by the campaign, crashes Blender 5.0.1
itself. A hang cannot be had from Blender on demand, and a crash only from a file some Blender
version happens to crash on, so both are also a stand-in worker (the same subprocess path, the
same reader) that hangs or crashes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ASSETS, need_tool
from fuzz import fbx_tree
from fuzz.fbx_mutate import CANARY_PNG, _png
from fuzz.file_mutant import CANARY_ABS, FileMutant
from fuzz.oracle import run_cli

import bonevat.reference.blender as blender
from bonevat.errors import InputError
from bonevat.io import blender_reader

#: Seconds one refused file may take through the command: a Blender start and import on a busy
#: 2-core machine (about 3-6 s measured), with room; a hang is cut by BONEVAT_BLENDER_TIMEOUT first.
LIMIT = 120.0


def _need_blender() -> None:
    need_tool(blender.blender_available(), "Blender's Python module (bpy)")


@pytest.fixture(scope="module")
def seeds():
    _need_blender()
    from fuzz.seeds import seed_folder

    return seed_folder()


def _fbx_with(seed: Path, edit) -> bytes:
    tree = fbx_tree.parse(seed.read_bytes())
    edit(tree)
    return fbx_tree.write(tree)


#: The worker's address space in the huge-count case (GiB): above Blender's own (about 1.3 GiB
#: measured), below what the declared array needs.
MEMORY_GB = 2


def _huge_count(tree):
    (verts,) = [n for n in tree.find(b"Vertices") if n.props][:1]
    # 1.5 GiB of doubles declared, a few hundred held: Blender's parser sizes its zlib buffer by the
    # declaration, which the worker's limit refuses (without it: 1.5 GiB taken, then a size mismatch)
    verts.props[0][1].length = (3 << 29) // 8


def _far_keys(tree):
    for n in tree.find(b"KeyTime"):
        times = n.props[0][1].values(b"l")
        times[0] = -(2**62)  # FBX ticks: about -1.5e8 years before the other keys
        n.props[0][1] = fbx_tree.Array.of(times, b"l")


def _bad_struct_index(blend: bytes) -> bytes:
    """The first object block's SDNA struct index (a .blend 5.0 block header: code, SDNA index,
    old address, length, count) set to 2**31 - 1, past Blender's struct catalogue."""
    assert blend.startswith(b"BLENDER17-01v"), "a .blend with Blender 5.0's large block headers"
    at = blend.find(b"OB\0\0", 24)
    return blend[: at + 4] + (2**31 - 1).to_bytes(4, "little") + blend[at + 8 :]


def _cases(seeds: Path) -> dict[str, tuple[str, bytes, str]]:
    fbx = seeds / "RiggedSimple.fbx"
    data = fbx.read_bytes()
    rng = np.random.default_rng(7)
    blend = (seeds / "RiggedSimple-plain.blend").read_bytes()
    return {
        # Blender 5.0.1 dereferences the index unchecked and dies with SIGSEGV (fuzz seed 511)
        "Blender crashes": (
            "crash.blend",
            _bad_struct_index(blend),
            "Blender crashed (SIGSEGV) while reading it",
        ),
        "truncated": ("cut.fbx", data[: len(data) * 2 // 5], "not an FBX file Blender can read"),
        "huge array count": ("count.fbx", _fbx_with(fbx, _huge_count), "reading the FBX: ran out of memory"),
        "keys 1e8 years apart": ("keys.fbx", _fbx_with(fbx, _far_keys), "frames allowed"),
        "garbage .blend": ("junk.blend", b"BLENDER-v500" + rng.bytes(4096), "Blender cannot open it"),
    }


CASES = ("truncated", "huge array count", "keys 1e8 years apart", "garbage .blend", "Blender crashes")


@pytest.mark.parametrize("case", CASES)
def test_a_damaged_file_ends_in_one_line_exit_2_and_nothing_written(seeds, tmp_path, monkeypatch, case):
    monkeypatch.setenv(blender_reader.MEMORY_VARIABLE, str(MEMORY_GB))
    name, data, expected = _cases(seeds)[case]
    source = tmp_path / name
    source.write_bytes(data)
    t0 = time.perf_counter()
    outcome = run_cli(source, tmp_path / "run", timeout=LIMIT)
    assert outcome.status == "clean", outcome.describe()  # exit 2, one line, nothing left anywhere
    assert expected in outcome.message and name in outcome.message, outcome.message
    assert time.perf_counter() - t0 < LIMIT


def test_fbx_textures_outside_the_folder_are_never_opened(seeds, tmp_path):
    """CesiumMan's FBX with its texture paths pointing beside the folder by a relative path, which
    Blender's importer joins to the FBX's folder and opened (Blender 5.0, io_scene_fbx
    ``blen_read_texture_image``). The bake succeeds without the image, notes it, and inotify sees
    no open of the canary. (A symlink inside the folder to the canary, and the other routes, are
    the FBX campaign's ``texture_path`` mutation.)"""
    for path in (f"../outside/{CANARY_PNG}",):

        def render(subs, path=path):
            def edit(tree):
                for holder in tree.walk():
                    if holder.name in (b"Video", b"Texture"):
                        for c in holder.children:
                            if c.name in (b"Filename", b"FileName", b"RelativeFilename"):
                                c.props[0][1] = path.encode()

            return _fbx_with(seeds / "CesiumMan.fbx", edit)

        files = {"mutant.fbx": render, "link.png": ("symlink", CANARY_ABS)}
        mutant = FileMutant(0, "CesiumMan.fbx", "mutant.fbx", files, {CANARY_PNG: _png()}, "fbx", [path])
        root = tmp_path / path.replace("/", "_")
        outcome = run_cli(mutant, root, timeout=LIMIT)
        assert outcome.status == "baked", outcome.describe()
        meta = json.loads((root / "out" / "bake" / "bonevat.json").read_text())
        assert "image 'Image_0' is outside the source's folder" in json.dumps(meta), path


#: One Blender run writes the .blend cases: a file with a registered text block and a Python
#: driver expression, each of which makes a folder when it runs; a library in outside/; a file in
#: src/ linking an object from it (relative path //../outside/lib.blend).
WRITE_BLENDS = textwrap.dedent(
    """
    import sys, bpy
    from bonevat.reference.blender_worker import IMPORT_OPTIONS
    asset, folder, marker = sys.argv[1:4]

    def load():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.import_scene.gltf(filepath=asset, **IMPORT_OPTIONS)

    load()
    text = bpy.data.texts.new("boot.py")
    text.write(f"import os\\nos.makedirs({marker + '-text'!r}, exist_ok=True)\\n")
    text.use_module = True  # a registered text block: runs when the file loads with scripts on
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    fc = arm.pose.bones[0].driver_add("location", 0)
    fc.driver.type = "SCRIPTED"
    fc.driver.expression = f"__import__('os').makedirs({marker + '-driver'!r}, exist_ok=True) or 0"
    bpy.ops.wm.save_as_mainfile(filepath=f"{folder}/scripted.blend")
    load()
    bpy.ops.wm.save_as_mainfile(filepath=f"{folder}/outside/lib.blend")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(f"{folder}/outside/lib.blend", link=True, relative=True) as (have, want):
        want.objects = list(have.objects)
    for obj in want.objects:
        bpy.context.scene.collection.objects.link(obj)
    bpy.ops.wm.save_as_mainfile(filepath=f"{folder}/src/linking.blend", relative_remap=True)
    """
)

OPEN_WITH_SCRIPTS = textwrap.dedent(
    """
    import sys, bpy
    bpy.ops.wm.open_mainfile(filepath=sys.argv[1], use_scripts=True)
    bpy.context.scene.frame_set(2)
    """
)


@pytest.fixture(scope="module")
def blends(tmp_path_factory):
    _need_blender()
    folder = tmp_path_factory.mktemp("blends")
    (folder / "outside").mkdir()
    (folder / "src").mkdir()
    marker = folder / "ran"
    subprocess.run(
        [sys.executable, "-c", WRITE_BLENDS, str(ASSETS / "RiggedSimple.glb"), str(folder), str(marker)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    for made in folder.glob("ran-*"):  # the writing process may have evaluated the driver itself
        made.rmdir()
    return folder


def test_a_blends_scripts_and_python_drivers_never_run(blends, tmp_path):
    """Opened with scripts allowed, the file's text block and driver both run (the control: its
    code is live); baked by bonevat, neither does, and the bake succeeds."""
    source = blends / "scripted.blend"
    subprocess.run([sys.executable, "-c", OPEN_WITH_SCRIPTS, str(source)], check=True, capture_output=True)
    assert sorted(p.name for p in blends.glob("ran-*")) == ["ran-driver", "ran-text"]
    for made in blends.glob("ran-*"):
        made.rmdir()
    outcome = run_cli(source, tmp_path / "run", timeout=LIMIT)
    assert outcome.status == "baked", outcome.describe()
    assert not list(blends.glob("ran-*"))


def test_a_library_linked_from_outside_is_refused_before_blender_reads_it(blends, tmp_path):
    """Blender reads a .blend's linked libraries while it opens the file: bonevat finds the
    library paths in the file's Library blocks first and refuses, and inotify sees no open of the
    library beside the folder."""
    files = {"mutant.blend": (blends / "src" / "linking.blend").read_bytes()}
    outside = {"lib.blend": (blends / "outside" / "lib.blend").read_bytes()}
    mutant = FileMutant(0, "linking.blend", "mutant.blend", files, outside, "fbx", ["links ../outside"])
    outcome = run_cli(mutant, tmp_path / "run", timeout=LIMIT)
    assert outcome.status == "clean", outcome.describe()
    assert "links the library '//../outside/lib.blend' from outside its folder" in outcome.message


# --- a worker that crashes or hangs (no Blender needed) -----------------------------------------

CRASHING = """
import ctypes, os, sys
os.makedirs(os.path.join(os.environ["TMPDIR"], "blender_leftover"))  # as a crashed Blender leaves
print("Traceback (most recent call last):\\nKeyError: 'x'", file=sys.stderr, flush=True)
ctypes.string_at(0)
"""

HANGING = """
import subprocess, sys, time
child = subprocess.Popen(["sleep", "300"])
open(sys.argv[0] + ".pid", "w").write(str(child.pid))
time.sleep(300)
"""

TALKATIVE = """
import sys
sys.stdin.read()
print("bonevat-worker-reason: Blender's FBX importer refused it (no armature)", file=sys.stderr)
print("Error: Not freed memory blocks: 3, total unfreed memory 0.000305 MB", file=sys.stderr)
sys.exit(1)
"""


@pytest.fixture
def stand_in(tmp_path, monkeypatch):
    """Replace the Blender worker by a module written here; the process's TMPDIR is a folder that
    must stay empty."""
    folder = tmp_path / "worker"
    folder.mkdir()
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(blender, "blender_available", lambda: True)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(folder), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.setenv("TMPDIR", str(temp))
    monkeypatch.setattr(tempfile, "tempdir", None)

    def use(body: str) -> Path:
        (folder / "stand_in_worker.py").write_text(body)
        monkeypatch.setattr(blender_reader, "WORKER", "stand_in_worker")
        source = tmp_path / "rig.fbx"
        source.write_bytes(b"Kaydara FBX Binary  \x00")
        return source

    yield use, temp


def test_a_crashed_worker_is_one_line_and_leaves_no_temporary_files(stand_in):
    use, temp = stand_in
    source = use(CRASHING)
    with pytest.raises(InputError) as err:
        blender_reader.read_blender_source(source)
    assert str(err.value) == f"{source}: Blender crashed (SIGSEGV) while reading it"
    assert not list(temp.iterdir())


def test_a_hung_worker_is_killed_with_what_it_started(stand_in, monkeypatch, tmp_path):
    use, temp = stand_in
    source = use(HANGING)
    monkeypatch.setenv(blender_reader.TIMEOUT_VARIABLE, "3")
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=r"did not finish reading it within 3 s \(BONEVAT_BLENDER_TIMEOUT"):
        blender_reader.read_blender_source(source)
    assert time.perf_counter() - t0 < 3 + 10
    pid = int((tmp_path / "worker" / "stand_in_worker.py.pid").read_text())
    for _ in range(50):  # the sleeping grandchild is gone too (killed with the worker's session)
        if not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text():
            break
        time.sleep(0.1)
    else:
        pytest.fail(f"the worker's child {pid} outlived the time limit")
    assert not list(temp.iterdir())


def test_the_workers_reason_is_its_marked_line_not_blenders_last_words(stand_in):
    use, _ = stand_in
    source = use(TALKATIVE)
    with pytest.raises(InputError) as err:
        blender_reader.read_blender_source(source)
    assert str(err.value) == f"{source}: Blender's FBX importer refused it (no armature)"
