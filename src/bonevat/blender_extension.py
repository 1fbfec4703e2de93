"""bonevat's Blender add-on packaged as a Blender extension (Blender 4.2+), with bonevat inside.

A stock Blender's Python has numpy and nothing of bonevat's, so the add-on alone cannot bake. An
extension zip holds ``blender_manifest.toml``, the add-on's ``__init__.py`` and, under ``wheels/``,
the wheels its ``wheels`` list names; Blender extracts those into its extensions' own
site-packages on install and puts that folder on ``sys.path`` (Blender 5.0:
``addon_utils._extension_sync_wheels``). The zip carries bonevat's own wheel (built from its source
tree, or repacked from the installed distribution) and the wheels of what the add-on's export path
imports — :data:`BUNDLED` and their dependencies, for each chosen platform and Blender's Python
version, fetched with ``pip`` from the package index — but never numpy, which is Blender's own.
bonevat's wheel has a label of its code in its version (:func:`labelled_wheel` says why).

Blender reads the platforms a wheel serves from its file name and the Python versions from its
``cp311`` / ``abi3`` / ``py3`` tag (``bl_pkg/cli/blender_ext.py``,
``blender_platforms_from_wheel_platform`` and ``python_versions_from_wheel``), and refuses to
install an extension whose wheels need another Python than its own.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from urllib.parse import unquote, urlsplit

from bonevat.errors import InputError

#: The extension's id: Blender enables it as ``bl_ext.<repository>.bonevat``.
EXTENSION_ID = "bonevat"
#: The first Blender with extensions; Blender 4.2 to 5.0 bundle Python 3.11.
BLENDER_VERSION_MIN = "4.2.0"
DEFAULT_PYTHON = "3.11"
#: bonevat's requirements that baking, writing and verifying a bake import (numba and llvmlite: the
#: compiled kernels, which the decoder and the LOD measurement import); click and threadpoolctl serve
#: only the command line and batch bakes, and numpy is Blender's own.
BUNDLED = ("pygltflib", "openexr", "tqdm", "numba", "llvmlite")
#: Never bundled: Blender ships it, and a second copy ahead of Blender's on sys.path would shadow it.
BLENDER_OWN = ("numpy",)
#: Blender's platform names → the wheel platform tag pip is asked for. Blender 4.2+ needs glibc
#: 2.28 on Linux and macOS 11.2 on Mac; pip also accepts wheels tagged for older systems.
PLATFORM_TAGS = {
    "linux-x64": "manylinux_2_28_x86_64",
    "linux-arm64": "manylinux_2_28_aarch64",
    "macos-x64": "macosx_11_0_x86_64",
    "macos-arm64": "macosx_11_0_arm64",
    "windows-x64": "win_amd64",
    "windows-arm64": "win_arm64",
}
#: How long one pip call may take (resolving against the index, or downloading).
PIP_TIMEOUT_S = 600


def this_platform() -> str:
    """This machine's platform as Blender names it (``linux-x64``, ``macos-arm64``, ...); the
    add-on's ``blender_platform`` says the same inside Blender."""
    system = platform.system().lower().replace("darwin", "macos")
    machine = platform.machine().lower()
    machine = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64"}.get(machine, machine)
    return f"{system}-{machine}"


@dataclass(frozen=True)
class Extension:
    """What :func:`write_extension` wrote."""

    path: Path
    platforms: tuple[str, ...]
    python_version: str
    wheels: tuple[str, ...]

    @property
    def text(self) -> str:
        size = self.path.stat().st_size / 2**20
        return (
            f"wrote {self.path}: the bonevat extension for Blender {BLENDER_VERSION_MIN[:3]}+ on "
            f"{', '.join(self.platforms)} (Python {self.python_version}; {len(self.wheels)} wheels, "
            f"{size:.1f} MiB); install it with Edit > Preferences > Get Extensions > Install from Disk"
        )


def _pip(
    args: list[str], what: str, fix: str = "is the package index reachable?"
) -> subprocess.CompletedProcess:
    """Run this Python's pip; a failure is an InputError naming ``what`` and pip's last error."""
    cmd = [sys.executable, "-m", "pip", "--disable-pip-version-check", *args]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=PIP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise InputError(what, f"pip took over {PIP_TIMEOUT_S} s") from None
    if proc.returncode != 0:
        lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
        errors = [ln for ln in lines if ln.startswith("ERROR:")] or lines or ["no output"]
        if "No module named pip" in proc.stderr:
            raise InputError(what, "pip is not installed", f"{sys.executable} -m ensurepip")
        raise InputError(what, f"pip failed: {errors[-1]}", fix)
    return proc


_PLATFORM_FIX = "is the package index reachable, and are --platform and --python-version Blender's?"


def _requirements() -> list[str]:
    """bonevat's own requirement lines for :data:`BUNDLED` (the versions it is tested with)."""
    wanted = set(BUNDLED)
    out = []
    for line in metadata.requires("bonevat") or []:
        if "extra ==" in line:
            continue
        name = re.split(r"[\s<>=!~;\[(]", line, maxsplit=1)[0]
        if _canonical(name) in wanted:
            out.append(line)
    if len(out) != len(wanted):
        raise InputError("bonevat", f"its metadata lacks requirements for {sorted(wanted)}")
    return out


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _resolve(
    requirements: list[str], blender_platform: str, python_version: str, work: Path
) -> dict[str, str]:
    """``{name==version: wheel file name}`` for ``requirements`` and every dependency on one
    platform, as pip resolves them (nothing downloaded but metadata), without :data:`BLENDER_OWN`."""
    report = work / f"resolve-{blender_platform}.json"
    _pip(
        [
            "install",
            "--dry-run",
            "--ignore-installed",
            "--quiet",
            "--report",
            str(report),
            "--target",
            str(work / f"target-{blender_platform}"),
            *_target_options(blender_platform, python_version),
            *requirements,
        ],
        f"wheels for {blender_platform} (Python {python_version})",
        _PLATFORM_FIX,
    )
    own = {_canonical(n) for n in BLENDER_OWN}
    return {
        f"{item['metadata']['name']}=={item['metadata']['version']}": unquote(
            urlsplit(item["download_info"]["url"]).path.rsplit("/", 1)[-1]
        )
        for item in json.loads(report.read_text())["install"]
        if _canonical(item["metadata"]["name"]) not in own
    }


def _target_options(blender_platform: str, python_version: str) -> list[str]:
    return [
        "--only-binary=:all:",
        "--platform",
        PLATFORM_TAGS[blender_platform],
        "--python-version",
        python_version,
        "--implementation",
        "cp",
    ]


def _download(pins: dict[str, str], blender_platform: str, python_version: str, dest: Path) -> list[Path]:
    """The wheels of ``pins`` (``{name==version: file name}``) for one platform in ``dest``;
    pip downloads those not there already into a private folder, and each whole file is then
    moved in (so a cache shared by two builds never holds half a wheel)."""
    missing = [pin for pin, name in pins.items() if not (dest / name).is_file()]
    what = f"wheels for {blender_platform} (Python {python_version})"
    if missing:
        options = _target_options(blender_platform, python_version)
        with tempfile.TemporaryDirectory(prefix=".download-", dir=dest) as tmp:
            _pip(["download", "--no-deps", "--quiet", "--dest", tmp, *options, *missing], what, _PLATFORM_FIX)
            for wheel in Path(tmp).glob("*.whl"):
                os.replace(wheel, dest / wheel.name)
    absent = [name for name in pins.values() if not (dest / name).is_file()]
    if absent:
        raise InputError(what, f"pip did not save {', '.join(absent)}")
    return [dest / name for name in pins.values()]


def _source_tree() -> Path | None:
    """bonevat's source checkout when it runs from one (an editable install), else None."""
    root = Path(__file__).resolve().parents[2]
    pyproject = root / "pyproject.toml"
    if not (pyproject.is_file() and (root / "src" / "bonevat" / "__init__.py").is_file()):
        return None
    import tomllib

    name = tomllib.loads(pyproject.read_text()).get("project", {}).get("name")
    return root if name == "bonevat" else None


def build_bonevat_wheel(dest: Path) -> Path:
    """bonevat's own wheel, into ``dest``: built by pip from a copy of the source tree (so no
    build folder lands in the checkout), or repacked from the installed distribution; either
    way with the content label of :func:`labelled_wheel`."""
    root = _source_tree()
    if root is None:
        return repack_installed(metadata.distribution("bonevat"), dest)
    with tempfile.TemporaryDirectory(prefix="bonevat-wheel-") as tmp:
        copy, built = Path(tmp) / "bonevat", Path(tmp) / "built"
        ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
        shutil.copytree(root / "src", copy / "src", ignore=ignore)
        for name in ("pyproject.toml", "README.md", "LICENSE"):
            if (root / name).is_file():
                shutil.copy2(root / name, copy / name)
        _pip(["wheel", "--no-deps", "--quiet", "--wheel-dir", str(built), str(copy)], "bonevat's wheel")
        (wheel,) = built.glob("bonevat-*.whl")
        with zipfile.ZipFile(wheel) as z:
            members = {n: z.read(n) for n in z.namelist() if not n.endswith("/")}
    return labelled_wheel(members, dest)


#: Files an installer adds to a dist-info folder; a wheel never holds them.
_INSTALLER_FILES = ("INSTALLER", "REQUESTED", "direct_url.json", "RECORD")


def repack_installed(dist: metadata.Distribution, dest: Path) -> Path:
    """A wheel of an installed (non-editable) pure-Python distribution: its files as RECORD
    lists them, without compiled caches, scripts or installer files (:func:`labelled_wheel`)."""
    name, version = dist.metadata["Name"], dist.version
    info = f"{name}-{version}.dist-info"
    files = [
        f
        for f in dist.files or []
        if not f.parts[0] == ".."
        and "__pycache__" not in f.parts
        and not (f.parts[0] == info and f.name in _INSTALLER_FILES)
    ]
    if not any(f.parts[0] == name for f in files) or not any(f.parts[:2] == (info, "WHEEL") for f in files):
        raise InputError(
            f"{name} {version}",
            "is installed without its files (an editable install outside its source tree)",
            "reinstall it with pip install from a wheel or its source folder",
        )
    return labelled_wheel({f.as_posix(): Path(dist.locate_file(f)).read_bytes() for f in files}, dest)


def content_label(members: dict[str, bytes]) -> str:
    """12 hex digits of SHA-256 over a wheel's package files (names and bytes, not its dist-info)."""
    digest = hashlib.sha256()
    for path in sorted(m for m in members if ".dist-info/" not in m):
        digest.update(path.encode() + b"\0" + hashlib.sha256(members[path]).digest())
    return digest.hexdigest()[:12]


def labelled_wheel(members: dict[str, bytes], dest: Path) -> Path:
    """Write the wheel of ``members`` (one pure-Python distribution) into ``dest`` with its
    version's local label set to :func:`content_label`, and a fresh RECORD.

    Blender extracts a bundled wheel only when no wheel of that name and version is extracted
    already (Blender 5.0, ``_bpy_internal/extensions/wheel_manager.py`` ``apply_action``), so an
    extension rebuilt from changed bonevat code with an unchanged version would keep running the
    old code; with the label, changed code is a new version and the same code the same one."""
    (info,) = {m.split("/", 1)[0] for m in members if m.split("/", 1)[0].endswith(".dist-info")}
    name, version = info.removesuffix(".dist-info").rsplit("-", 1)
    labelled = f"{version.split('+')[0]}+{content_label(members)}"
    new_info = f"{name}-{labelled}.dist-info"
    path = dest / f"{name}-{labelled}-py3-none-any.whl"
    record = []
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for member, data in sorted(members.items()):
            top, _, rest = member.partition("/")
            if top == info:
                if rest == "RECORD":
                    continue
                if rest == "METADATA":
                    data = re.sub(
                        rb"^Version: .*$", f"Version: {labelled}".encode(), data, count=1, flags=re.M
                    )
                member = f"{new_info}/{rest}"
            z.writestr(member, data)
            digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
            record.append(f"{member},sha256={digest},{len(data)}")
        record.append(f"{new_info}/RECORD,,")
        z.writestr(f"{new_info}/RECORD", "\n".join(record) + "\n")
    return path


def manifest_text(platforms: tuple[str, ...], wheels: tuple[str, ...]) -> str:
    """``blender_manifest.toml`` (schema 1.0.0) for the extension."""
    import bonevat

    def strings(items) -> str:
        return "[\n" + "".join(f"  {json.dumps(s)},\n" for s in items) + "]"

    return "\n".join(
        [
            'schema_version = "1.0.0"',
            f'id = "{EXTENSION_ID}"',
            f"version = {json.dumps(bonevat.__version__)}",
            'name = "bonevat (bone VAT)"',
            'tagline = "Bake an armature into a bone animation texture and verify it"',
            'maintainer = "bonevat"',
            'type = "add-on"',
            'tags = ["Animation", "Import-Export"]',
            f'blender_version_min = "{BLENDER_VERSION_MIN}"',
            'license = ["SPDX:MIT"]',
            f"platforms = {strings(platforms)}",
            f"wheels = {strings(f'./wheels/{w}' for w in wheels)}",
            "",
            "[permissions]",
            'files = "Write the bake (texture, GLB, bonevat.json) to the chosen folder"',
            "",
        ]
    )


def write_extension(
    path: str | Path,
    *,
    platforms: tuple[str, ...] | list[str] = (),
    python_version: str = DEFAULT_PYTHON,
    cache: str | Path | None = None,
) -> Extension:
    """Write the extension zip at ``path`` (atomically) for ``platforms`` (Blender's names;
    empty: this machine's) and Blender's ``python_version``. ``cache`` keeps downloaded wheels
    between calls (default: a temporary folder)."""
    path = Path(path)
    platforms = tuple(dict.fromkeys(platforms or (this_platform(),)))
    unknown = [p for p in platforms if p not in PLATFORM_TAGS]
    if unknown:
        raise InputError(
            "--platform", f"unknown platform {unknown[0]!r}", f"one of {', '.join(PLATFORM_TAGS)}"
        )
    if not re.fullmatch(r"3\.\d{1,2}", python_version):
        raise InputError("--python-version", f"{python_version!r} is not a Python 3 version such as 3.11")
    from bonevat.blender_export import addon_folder

    with tempfile.TemporaryDirectory(prefix="bonevat-extension-") as tmp:
        work = Path(tmp)
        dest = Path(cache) if cache is not None else work / "wheels"
        dest.mkdir(parents=True, exist_ok=True)
        requirements = _requirements()
        # building bonevat's wheel and asking the index run side by side (both mostly wait)
        with ThreadPoolExecutor(max_workers=1 + len(platforms)) as pool:
            own = pool.submit(build_bonevat_wheel, work)
            resolved = [pool.submit(_resolve, requirements, p, python_version, work) for p in platforms]
            wheels = {w.name: w for w in [own.result()]}
            for p, pins in zip(platforms, resolved, strict=True):
                wheels.update((w.name, w) for w in _download(pins.result(), p, python_version, dest))
        names = tuple(sorted(wheels))
        tmp_zip = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with zipfile.ZipFile(tmp_zip, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("blender_manifest.toml", manifest_text(platforms, names))
                z.write(addon_folder() / "__init__.py", "__init__.py")
                for name in names:
                    # wheels are zips already: stored, not compressed again
                    z.write(wheels[name], f"wheels/{name}", compress_type=zipfile.ZIP_STORED)
            tmp_zip.replace(path)
        except OSError as exc:
            tmp_zip.unlink(missing_ok=True)
            raise InputError(path, f"cannot be written ({exc.strerror or exc})") from None
    return Extension(path, platforms, python_version, names)
