"""Run a page in headless Chromium (Debian's ``chromium``) through npm ``playwright-core``: for the
browser tests and the browser benchmark. Never downloads a browser."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

from bonevat.web import web_dir

#: Extra flags for WebGPU in headless Chromium on a CPU-only machine (SwiftShader's Vulkan).
WEBGPU_FLAGS = ("--enable-unsafe-webgpu", "--enable-features=Vulkan")
#: ... for a page that draws WebGPU into a canvas (Babylon's WebGPUEngine): ``--use-vulkan=swiftshader``
#: puts the browser's own Vulkan (compositing, the canvas's shared images) on SwiftShader, as
#: WebGPU's adapter is. Left to the system's Vulkan loader (Chromium's default, here Mesa's
#: lavapipe), the first frame a WebGPU canvas presents loses the device ("A valid external Instance
#: reference no longer exists."), with or without Babylon; a compute-only page (WEBGPU_FLAGS) never
#: presents and never sees it. See docs/engines/babylon.md, "WebGPU".
WEBGPU_CANVAS_FLAGS = (*WEBGPU_FLAGS, "--use-vulkan=swiftshader")
#: Console lines Chromium itself prints, not a page: navigator.gpu without an adapter (headless
#: Chromium without WEBGPU_FLAGS) answers requestAdapter() with null and warns once per call.
BROWSER_NOTES = ("No available adapters.",)
#: ... and the GL driver's performance hints, which ANGLE forwards as warnings when it happens to
#: stall (e.g. "GPU stall due to ReadPixels" while a page reads pixels back): timing, not a fault.
DRIVER_PERFORMANCE_NOTE = "GL Driver Message (OpenGL, Performance"


def browser_note(text: str) -> bool:
    """Whether a console line is Chromium's own (:data:`BROWSER_NOTES`, driver performance hints)."""
    return text in BROWSER_NOTES or DRIVER_PERFORMANCE_NOTE in text


def chromium_path() -> str | None:
    return os.environ.get("BONEVAT_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


def playwright_root(start: Path | None = None) -> Path | None:
    """The folder whose node_modules holds playwright-core (the current folder or above)."""
    base = (start or Path.cwd()).resolve()
    for folder in [base, *base.parents]:
        if (folder / "node_modules" / "playwright-core" / "package.json").exists():
            return folder
    return None


def browser_available(root: Path | None = None) -> tuple[bool, str]:
    if shutil.which("node") is None:
        return False, "node is not on PATH"
    if chromium_path() is None:
        return False, "chromium is not installed (apt-get install chromium)"
    if playwright_root(root) is None:
        return False, "npm playwright-core is not installed (npm ci)"
    return True, chromium_path() or ""


def run_page(
    url: str,
    *,
    timeout_s: float = 120,
    screenshot: Path | None = None,
    screenshot2: tuple[Path, int] | None = None,
    size: tuple[int, int] = (960, 540),
    flags: tuple[str, ...] = (),
    root: Path | None = None,
    offline: bool = False,
) -> dict:
    """Open ``url``, wait for ``window.__bonevat`` and return {result, console, errors}; optionally
    a screenshot then, and a second one ``screenshot2[1]`` ms later. ``offline``: requests to any
    other origin than ``url``'s are aborted and listed in errors ("blocked request: ...")."""
    node_root = playwright_root(root)
    if node_root is None:
        raise RuntimeError("npm playwright-core is not installed (npm ci)")
    cmd = [
        shutil.which("node") or "node",
        str(web_dir() / "run_page.mjs"),
        "--chromium",
        chromium_path() or "chromium",
        "--url",
        url,
        "--timeout",
        str(int(timeout_s * 1000)),
        "--width",
        str(size[0]),
        "--height",
        str(size[1]),
    ]
    if screenshot is not None:
        cmd += ["--screenshot", str(screenshot)]
    if screenshot2 is not None:  # (path, milliseconds after the first)
        cmd += ["--screenshot2", str(screenshot2[0]), "--wait2", str(screenshot2[1])]
    for f in flags:
        cmd += ["--arg", f]
    if offline:
        cmd += ["--offline", "1"]
    env = {**os.environ, "BONEVAT_NODE_ROOT": str(node_root)}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s + 90, env=env)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"browser run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(lines[-1])
