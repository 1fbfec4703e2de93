"""The web side of bonevat: the three.js package (``bonevat-three/``), the viewer page
(``view/``) and the small local HTTP server that serves them with a bake. Nothing here is imported
by ``import bonevat``; none of it needs a browser to be imported."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

#: The three.js ES module, as shipped in the package and copied into every bake's shaders/.
THREE_MODULE = "bonevat-three/bonevat-three.js"


def web_dir() -> Path:
    """The folder holding the package's web files (a real folder: the package is not zipped)."""
    return Path(str(resources.files("bonevat.web")))


def three_module_text() -> str:
    return resources.files("bonevat.web").joinpath(THREE_MODULE).read_text()


def find_three(start: Path | None = None) -> Path | None:
    """The three.js npm package (a folder with build/three.module.js): ``$BONEVAT_THREE``, else
    ``node_modules/three`` in the current folder, the repository this package sits in, or above."""
    import os

    env = os.environ.get("BONEVAT_THREE")
    if env:
        p = Path(env)
        return p if (p / "build" / "three.module.js").exists() else None
    seen = set()
    for base in [start or Path.cwd(), Path(__file__).resolve()]:
        for folder in [base, *base.parents]:
            if folder in seen:
                continue
            seen.add(folder)
            p = folder / "node_modules" / "three"
            if (p / "build" / "three.module.js").exists():
                return p
    return None
