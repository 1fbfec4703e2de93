"""Copy into the package the part of three.js that bonevat's web pages import.

`bonevat view` must work after `pip install bonevat` alone, so the package carries the three.js
files its pages load: the module build, and the addons (``three/addons/...``) the viewer and
bonevat-three import, followed through their own relative imports. The copy keeps the npm
package's layout (``build/``, ``examples/jsm/``), so ``--three DIR`` takes an npm ``three`` folder
in its place, and carries three.js's MIT LICENSE and a package.json naming the version.

    python tools/vendor_three.py            # from node_modules/three (the version package-lock.json pins)
    python tools/vendor_three.py --check    # exit 1 when the packaged copy differs from that
"""

from __future__ import annotations

import argparse
import json
import posixpath
import re
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WEB = ROOT / "src" / "bonevat" / "web"
#: The packaged copy (package-data in pyproject.toml lists its folders).
VENDORED = WEB / "three"
#: The pages whose imports decide what is copied: the viewer and bonevat-three.
ENTRY_FOLDERS = ("view", "bonevat-three")
#: Where the import map points the bare specifiers (src/bonevat/web/view/index.html).
BARE = {"three": "build/three.module.js"}
ADDONS = "three/addons/"
ADDONS_DIR = "examples/jsm/"

_SPECIFIER = re.compile(r"""(?:\bfrom\s*|\bimport\s*\(?\s*)(["'])([^"'\n]+)\1""")


def specifiers(text: str) -> list[str]:
    """Module specifiers of a JavaScript module's static and dynamic imports and re-exports."""
    # drop comments, whose examples ("import { X } from 'three/addons/...'") are not imports
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    text = re.sub(r"(?m)^\s*//.*$", "", text)
    return [m.group(2) for m in _SPECIFIER.finditer(text)]


def three_files(three: Path, entries: list[Path] | None = None) -> list[str]:
    """Paths inside the three.js package ``three`` that the entry modules need, sorted: the
    bare ``three`` build and each ``three/addons/`` module, and everything those import."""
    if entries is None:
        entries = sorted(p for folder in ENTRY_FOLDERS for p in (WEB / folder).glob("*.js"))
    todo: list[str] = []
    for entry in entries:
        for spec in specifiers(entry.read_text()):
            if spec in BARE:
                todo.append(BARE[spec])
            elif spec.startswith(ADDONS):
                todo.append(ADDONS_DIR + spec[len(ADDONS) :])
    need: set[str] = set()
    while todo:
        rel = todo.pop()
        if rel in need:
            continue
        path = three / rel
        if not path.is_file():
            raise FileNotFoundError(f"{path}: imported by bonevat's pages but not in {three}")
        need.add(rel)
        for spec in specifiers(path.read_text()):
            if spec in BARE:
                todo.append(BARE[spec])
            elif spec.startswith("."):
                todo.append(posixpath.normpath(posixpath.join(posixpath.dirname(rel), spec)))
    return sorted(need)


def pinned_version(root: Path = ROOT) -> str:
    """The three.js version package-lock.json pins."""
    lock = json.loads((root / "package-lock.json").read_text())
    return lock["packages"]["node_modules/three"]["version"]


def vendor(three: Path, dest: Path = VENDORED) -> list[str]:
    """Replace ``dest`` with the needed files of ``three``, its LICENSE and a package.json."""
    version = json.loads((three / "package.json").read_text())["version"]
    files = three_files(three)
    if dest.exists():
        shutil.rmtree(dest)
    for rel in files:
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(three / rel, dest / rel)
    shutil.copyfile(three / "LICENSE", dest / "LICENSE")
    (dest / "package.json").write_text(package_json(version))
    return files


def package_json(version: str) -> str:
    meta = {
        "name": "three",
        "version": version,
        "license": "MIT",
        "description": "The part of three.js that bonevat's viewer imports (tools/vendor_three.py)",
    }
    return json.dumps(meta, indent=2) + "\n"


def differences(three: Path, dest: Path = VENDORED) -> list[str]:
    """What differs between the packaged copy and a fresh one from ``three``: empty when in step."""
    want = {rel: (three / rel).read_bytes() for rel in three_files(three)}
    want["LICENSE"] = (three / "LICENSE").read_bytes()
    version = json.loads((three / "package.json").read_text())["version"]
    want["package.json"] = package_json(version).encode()
    have = {p.relative_to(dest).as_posix(): p.read_bytes() for p in dest.rglob("*") if p.is_file()}
    out = [f"missing {r}" for r in sorted(want.keys() - have.keys())]
    out += [f"not needed {r}" for r in sorted(have.keys() - want.keys())]
    out += [f"differs {r}" for r in sorted(want.keys() & have.keys()) if want[r] != have[r]]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--three", type=Path, default=ROOT / "node_modules" / "three")
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 when out of step")
    args = ap.parse_args(argv)
    version = json.loads((args.three / "package.json").read_text())["version"]
    if version != pinned_version():
        print(f"{args.three}: three {version}, package-lock.json pins {pinned_version()}", file=sys.stderr)
        return 1
    if args.check:
        diff = differences(args.three)
        for line in diff:
            print(line)
        return 1 if diff else 0
    files = vendor(args.three)
    size = sum((VENDORED / f).stat().st_size for f in files)
    print(f"three {version}: {len(files)} files, {size / 1e6:.2f} MB in {VENDORED.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
