"""``bonevat view``: the viewer page, three.js, bonevat-three, the bake and its source on 127.0.0.1."""

from __future__ import annotations

from pathlib import Path

from bonevat.errors import InputError
from bonevat.web import PACKAGED_BABYLON, find_three, three_has_build, web_dir

#: The page ``bonevat view --engine E`` opens, per engine.
ENGINE_PAGES = {"three": "", "babylon": "babylon.html"}


def view_routes(folder: str | Path, three: str | Path | None = None) -> dict[str, Path]:
    """URL prefix → folder for the viewer of the bake in ``folder``. Raises InputError naming what
    is missing (the bake, or three.js)."""
    from bonevat.io.bake_reader import read_metadata
    from bonevat.output import source_path

    folder = Path(folder)
    meta = read_metadata(folder)
    three_dir = Path(three) if three else find_three()
    if not three_has_build(three_dir):
        raise InputError(
            three_dir,
            "three.js not found (no build/three.module.js)",
            "pass --three an npm three folder (npm install three), or leave --three and BONEVAT_THREE "
            "unset for the copy bonevat ships",
        )
    routes = {
        "/": web_dir() / "view",
        "/three/": three_dir,
        "/bonevat-three/": web_dir() / "bonevat-three",
        # `--engine babylon`'s page (view/babylon.html): Babylon.js as bonevat ships it, bonevat-babylon
        "/babylon/": web_dir() / PACKAGED_BABYLON,
        "/bonevat-babylon/": web_dir() / "bonevat-babylon",
        "/bake/": folder,
    }
    source = source_path(folder, meta["source"])
    if source.name and source.exists():
        routes["/source/"] = source.parent
    return routes
