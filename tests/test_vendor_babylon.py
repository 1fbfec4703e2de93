"""The Babylon.js build bonevat ships (src/bonevat/web/babylon/, tools/vendor_babylon.py) is in step
with the pages that import it and with the versions package-lock.json pins."""

from __future__ import annotations

import json
import re
import subprocess
import sys

from conftest import ROOT, need_tool

from bonevat.web import PACKAGED_BABYLON, web_dir

sys.path.insert(0, str(ROOT / "tools"))
import vendor_babylon

BUILD = web_dir() / PACKAGED_BABYLON


def test_import_map_sends_every_babylon_import_of_the_pages_to_the_bundle():
    """A Babylon module a page imports but the map lacks would fail to resolve in the browser."""
    text = (BUILD / "importmap.js").read_text()
    mapped = dict(re.findall(r'"(@babylonjs/[^"]+)": "([^"]+)"', text))
    named, bare = vendor_babylon.entry_imports()
    wanted = named.keys() | bare
    assert wanted and wanted <= mapped.keys(), sorted(wanted - mapped.keys())
    assert set(mapped.values()) == {"/babylon/" + vendor_babylon.BUNDLE}


def test_build_names_the_pinned_versions_and_carries_the_licence():
    meta = json.loads((BUILD / "package.json").read_text())
    assert meta["bundles"] == vendor_babylon.pinned_versions()
    assert meta["license"] == "Apache-2.0"
    assert "Apache License" in (BUILD / "LICENSE").read_text()
    assert (BUILD / "NOTICE.md").exists()


def test_build_is_what_the_tool_makes_from_node_modules():
    esbuild = ROOT / "node_modules" / ".bin" / "esbuild"
    need_tool(esbuild.exists(), "npm esbuild (npm ci)")
    need_tool(
        vendor_babylon.versions() == vendor_babylon.pinned_versions(), "node_modules at the pinned Babylon"
    )
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "vendor_babylon.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
