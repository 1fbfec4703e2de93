"""``bonevat view``: the viewer page, three.js, bonevat-three, the bake and its source on 127.0.0.1."""

from __future__ import annotations

import json
from pathlib import Path

from bonevat.errors import InputError
from bonevat.web import find_three, web_dir


def view_routes(folder: str | Path, three: str | Path | None = None) -> dict[str, Path]:
    """URL prefix → folder for the viewer of the bake in ``folder``. Raises InputError naming what
    is missing (the bake, or three.js)."""
    folder = Path(folder)
    meta_path = folder / "bonevat.json"
    if not meta_path.exists():
        raise InputError(folder, "is not a bake folder (no bonevat.json)")
    meta = json.loads(meta_path.read_text())
    three_dir = Path(three) if three else find_three()
    if three_dir is None or not (three_dir / "build" / "three.module.js").exists():
        raise InputError(
            Path(three) if three else Path("node_modules/three"),
            "three.js not found",
            "npm install three (in this folder or the repository), or pass --three DIR / set BONEVAT_THREE",
        )
    routes = {
        "/": web_dir() / "view",
        "/three/": three_dir,
        "/bonevat-three/": web_dir() / "bonevat-three",
        "/bake/": folder,
    }
    source = Path(meta.get("source", {}).get("path", ""))
    if source.name and source.exists():
        routes["/source/"] = source.parent
    return routes
