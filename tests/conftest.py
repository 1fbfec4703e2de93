"""Shared fixtures: the shared assets, the glTF validator, the browser tests' server, and the CI
rule for missing tools."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

# every bake a test writes is validated against the published schema (tests/bake_schema.py)
from bake_schema import no_schema_violation, validate_every_bake  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "tests" / "assets"
ASSET_NAMES = ["RiggedSimple", "CesiumMan", "Soldier", "RobotExpressive"]
IN_CI = os.environ.get("CI", "").lower() == "true"


def pytest_addoption(parser):
    parser.addoption("--regen-golden", action="store_true", help="rewrite the golden images in tests/golden")


def need_tool(available: bool, what: str) -> None:
    """Skip when a tool is missing on a developer machine; fail under CI=true."""
    if not available:
        if IN_CI:
            pytest.fail(f"{what} is required under CI=true but is missing")
        pytest.skip(f"{what} not available")


def asset(name: str) -> Path:
    path = ASSETS / f"{name}.glb"
    need_tool(path.exists(), f"test asset {path}")
    return path


def validate_gltf(*files: Path) -> list[dict]:
    """Run Khronos glTF-Validator (npm gltf-validator) on files; one report dict per file."""
    node = shutil.which("node")
    module = ROOT / "node_modules" / "gltf-validator"
    need_tool(node is not None and module.exists(), "node + gltf-validator (npm ci)")
    out = subprocess.run(
        [node, str(ROOT / "tools" / "validate_gltf.mjs"), *map(str, files)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return json.loads(out.stdout)


@pytest.fixture(scope="session")
def baked_assets(tmp_path_factory):
    """Every shared asset baked once with default options: {name: (BakeResult, out_dir)}."""
    from bonevat.bake import bake
    from bonevat.output import write_bake

    root = tmp_path_factory.mktemp("baked")
    out = {}
    for name in ASSET_NAMES:
        result = bake(asset(name))
        out[name] = (result, write_bake(result, root / name.lower()))
    return out


_VARIANTS: dict = {}


@pytest.fixture(scope="session")
def baked_variant(tmp_path_factory):
    """bake(name, mode, precision) → the bake folder, each variant baked once per session (the
    browser tests of several engines read the same bakes)."""
    from bonevat.bake import BakeOptions, bake
    from bonevat.output import write_bake

    root = tmp_path_factory.mktemp("variants")

    def get(name: str, mode: str, precision: str) -> Path:
        key = (name, mode, precision)
        if key not in _VARIANTS:
            folder = root / f"{name}-{mode}-{precision}"
            write_bake(bake(asset(name), BakeOptions(mode=mode, precision=precision)), folder)
            _VARIANTS[key] = folder
        return _VARIANTS[key]

    get.root = root
    return get


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium driven by playwright-core (a failure under CI=true when missing)."""
    from bonevat.web.browser import browser_available

    ok, why = browser_available(ROOT)
    need_tool(ok, f"headless chromium + npm playwright-core (bash tools/install_browser.sh; npm ci): {why}")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The test pages, three.js and bonevat-three served on 127.0.0.1, and a folder served as
    /bakes/ that the module's tests bake into: (server, folder)."""
    from bonevat.web import web_dir
    from bonevat.web.server import StaticServer

    root = tmp_path_factory.mktemp("browser-bakes")
    routes = {
        "/pages/": ROOT / "tests" / "browser",
        "/three/": ROOT / "node_modules" / "three",
        "/bonevat-three/": web_dir() / "bonevat-three",
        "/bakes/": root,
    }
    with StaticServer(routes) as server:
        yield server, root
