"""Package hygiene: a light import, and the metadata schema document kept in step with the code."""

from __future__ import annotations

import json
import re
import subprocess
import sys

from conftest import ROOT


def test_import_bonevat_loads_nothing_heavy():
    code = (
        "import sys, bonevat; heavy = [m for m in ('wgpu', 'bpy', 'OpenEXR', 'pygltflib', 'tqdm', 'click')"
        " if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _keys(obj, prefix=""):
    """Dotted key paths of a JSON object; list items contribute their keys under ``name[]``."""
    out = set()
    if isinstance(obj, dict):
        for k, v in obj.items():
            path = f"{prefix}.{k}" if prefix else k
            out.add(path)
            out |= _keys(v, path)
    elif isinstance(obj, list):
        for item in obj:
            out |= _keys(item, prefix + "[]")
    return out


def test_metadata_schema_document_lists_every_key(tmp_path):
    from bonevat.cli import main

    assert main(["demo", "-o", str(tmp_path / "demo")]) == 0
    meta = json.loads((tmp_path / "demo" / "bonevat.json").read_text())
    doc = (ROOT / "docs" / "metadata.md").read_text()
    documented = set(re.findall(r"^\| `([^`]+)` \|", doc, flags=re.M))
    # keys only some bakes write say so: "(batch bakes only)"
    optional = set(re.findall(r"^\| `([^`]+)` \| \([^)]* only\)", doc, flags=re.M))
    emitted = _keys(meta)
    assert emitted - documented == set(), "keys written but not documented in docs/metadata.md"
    # keys under a list the demo leaves empty (it bakes without warnings) cannot appear
    empty_lists = {k for k in emitted if isinstance(_get(meta, k), list) and not _get(meta, k)}
    stale = {k for k in documented - emitted - optional if k.split("[]")[0] not in empty_lists}
    assert stale == set(), "keys documented but no longer written"


def _get(meta, dotted):
    node = meta
    for part in dotted.split("."):
        if not isinstance(node, dict):
            return None
        node = node.get(part.removesuffix("[]"))
    return node


def test_every_data_file_of_the_package_is_in_its_package_data():
    """An installed (not editable) bonevat carries only what package-data names: every file under
    src/bonevat that is not Python must match one of its patterns (a missing engine template once
    made `pip install . && bonevat demo` fail on a fresh machine)."""
    import fnmatch
    import tomllib

    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    patterns = patterns["bonevat"]
    package = ROOT / "src" / "bonevat"
    data = [
        p.relative_to(package).as_posix()
        for p in package.rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
    ]
    assert data, "the package has data files; the check has something to check"
    missing = [
        f
        for f in data
        if not any(fnmatch.fnmatch(f, pat) and f.count("/") == pat.count("/") for pat in patterns)
    ]
    assert missing == [], f"not in [tool.setuptools.package-data]: {missing}"
