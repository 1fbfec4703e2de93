"""Build into the package the part of Babylon.js that bonevat's Babylon pages import.

`bonevat view --engine babylon` must work after `pip install bonevat` alone, so the package carries
one ES module, ``babylon/babylon.module.js``: esbuild's bundle of exactly the Babylon modules
bonevat's Babylon code imports (each by its own path, ``@babylonjs/core/Meshes/mesh.js``, so that
what it registers on import is registered and nothing else is kept), at the versions
package-lock.json pins, with Babylon's Apache-2.0 licence and NOTICE beside it, and
``importmap.json``, the import map that sends each of those specifiers to the bundle.

    python tools/vendor_babylon.py            # from node_modules (npm ci), with node_modules/.bin/esbuild
    python tools/vendor_babylon.py --check    # exit 1 when the packaged build differs from a fresh one
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WEB = ROOT / "src" / "bonevat" / "web"
#: The packaged build (package-data in pyproject.toml lists the folder).
VENDORED = WEB / "babylon"
BUNDLE = "babylon.module.js"
#: The modules whose imports of Babylon decide the bundle: the viewer, bonevat-babylon, and the
#: side-by-side harness and benchmark (Babylon's own baked vertex animation), so that they run on
#: the packaged build.
ENTRY_GLOBS = (
    "src/bonevat/web/view/*.js",
    "src/bonevat/web/bonevat-babylon/*.js",
    "tests/browser/babylon_vat.js",
    "bench/browser/babylon_bench.js",
)
#: Where the import map sends every Babylon specifier (the viewer serves the build at /babylon/).
URL = "/babylon/" + BUNDLE
PACKAGES = ("@babylonjs/core", "@babylonjs/loaders")

_NAMED = re.compile(r"""\bimport\s*\{([^}]*)\}\s*from\s*(["'])(@babylonjs/[^"']+)\2""")
_BARE = re.compile(r"""\bimport\s*(["'])(@babylonjs/[^"']+)\1""")


def _strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r"(?m)^\s*//.*$", "", text)


def babylon_imports(text: str) -> tuple[dict[str, set[str]], set[str]]:
    """A module's named imports from Babylon ({specifier: names}) and its bare (side-effect) ones."""
    text = _strip_comments(text)
    named: dict[str, set[str]] = {}
    for m in _NAMED.finditer(text):
        names = {p.strip().split(" as ")[0].strip() for p in m.group(1).split(",") if p.strip()}
        named.setdefault(m.group(3), set()).update(names)
    return named, {m.group(2) for m in _BARE.finditer(text)}


def entry_imports(root: Path = ROOT) -> tuple[dict[str, set[str]], set[str]]:
    named: dict[str, set[str]] = {}
    bare: set[str] = set()
    for pattern in ENTRY_GLOBS:
        for path in sorted(root.glob(pattern)):
            n, b = babylon_imports(path.read_text())
            for spec, names in n.items():
                named.setdefault(spec, set()).update(names)
            bare |= b
    return named, bare


def entry_source(named: dict[str, set[str]], bare: set[str]) -> str:
    """The bundle's entry: each name re-exported from the module bonevat's code imports it from
    (once: the first specifier in sorted order), each side-effect module imported."""
    lines = [f'import "{spec}";' for spec in sorted(bare - named.keys())]
    seen: set[str] = set()
    for spec in sorted(named):
        names = sorted(named[spec] - seen)
        seen |= named[spec]
        if names:
            lines.append(f'export {{ {", ".join(names)} }} from "{spec}";')
    return "\n".join(lines) + "\n"


def import_map(named: dict[str, set[str]], bare: set[str]) -> dict:
    """Every Babylon specifier bonevat's pages import, sent to the one bundle."""
    return {"imports": {spec: URL for spec in sorted(named.keys() | bare)}}


def versions(root: Path = ROOT) -> dict[str, str]:
    return {
        p: json.loads((root / "node_modules" / p / "package.json").read_text())["version"] for p in PACKAGES
    }


def pinned_versions(root: Path = ROOT) -> dict[str, str]:
    lock = json.loads((root / "package-lock.json").read_text())
    return {p: lock["packages"][f"node_modules/{p}"]["version"] for p in PACKAGES}


def import_map_script(imports: dict) -> str:
    """A classic script that inserts the import map (plus the JSON object in its ``data-imports``,
    e.g. bonevat-babylon's address) before the page's module scripts: one line in a page's head."""
    return (
        "// The import map of bonevat's Babylon build (tools/vendor_babylon.py): sends every Babylon module\n"
        '// bonevat\'s pages import to babylon.module.js. <script src="/babylon/importmap.js"\n'
        '// data-imports=\'{"bonevat-babylon": "..."}\'></script> before the page\'s module scripts.\n'
        "(() => {\n"
        "  const me = document.currentScript;\n"
        f"  const imports = {{ ...{json.dumps(imports['imports'], indent=1)},\n"
        '    ...JSON.parse(me.dataset.imports ?? "{}") };\n'
        '  const map = document.createElement("script");\n'
        '  map.type = "importmap";\n'
        "  map.textContent = JSON.stringify({ imports });\n"
        "  me.after(map);\n"
        "})();\n"
    )


def build(dest: Path) -> None:
    """esbuild's minified ES-module bundle of :func:`entry_source` into ``dest``."""
    esbuild = ROOT / "node_modules" / ".bin" / "esbuild"
    if not esbuild.exists():
        raise SystemExit("vendor_babylon: node_modules/.bin/esbuild is missing (npm ci)")
    dest.parent.mkdir(parents=True, exist_ok=True)
    cmd = [str(esbuild), "--bundle", "--format=esm", "--minify", "--legal-comments=none"]
    cmd += ["--log-level=error", "--sourcefile=bonevat-babylon-entry.js", f"--outfile={dest}"]
    subprocess.run(cmd, input=entry_source(*entry_imports()), text=True, check=True, cwd=ROOT)


def package_json(found: dict[str, str]) -> str:
    meta = {
        "name": "bonevat-babylon-build",
        "private": True,
        "license": "Apache-2.0",
        "description": "The part of Babylon.js that bonevat's Babylon pages import, bundled by "
        "tools/vendor_babylon.py",
        "bundles": found,
    }
    return json.dumps(meta, indent=2) + "\n"


def vendor(dest: Path = VENDORED) -> Path:
    core = ROOT / "node_modules" / "@babylonjs" / "core"
    build(dest / BUNDLE)
    (dest / "LICENSE").write_bytes((core / "license.md").read_bytes())
    (dest / "NOTICE.md").write_bytes((core / "NOTICE.md").read_bytes())
    (dest / "package.json").write_text(package_json(versions()))
    (dest / "importmap.js").write_text(import_map_script(import_map(*entry_imports())))
    return dest / BUNDLE


def differences(dest: Path = VENDORED) -> list[str]:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        fresh = vendor(Path(tmp)).parent
        want = {p.name: p.read_bytes() for p in fresh.iterdir()}
    have = {p.name: p.read_bytes() for p in dest.iterdir()} if dest.is_dir() else {}
    out = [f"missing {r}" for r in sorted(want.keys() - have.keys())]
    out += [f"not needed {r}" for r in sorted(have.keys() - want.keys())]
    out += [f"differs {r}" for r in sorted(want.keys() & have.keys()) if want[r] != have[r]]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 when out of step")
    args = ap.parse_args(argv)
    found, pinned = versions(), pinned_versions()
    if found != pinned:
        print(f"node_modules holds {found}, package-lock.json pins {pinned}", file=sys.stderr)
        return 1
    if args.check:
        diff = differences()
        for line in diff:
            print(line)
        return 1 if diff else 0
    bundle = vendor()
    print(f"{found}: {bundle.stat().st_size / 1e6:.2f} MB in {bundle.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
