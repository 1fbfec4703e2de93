"""The web side of bonevat: the three.js package (``bonevat-three/``), the Babylon.js package
(``bonevat-babylon/``), the viewer page
(``view/``), the part of three.js the viewer imports (``three/``) and the small local HTTP server
that serves them with a bake. Nothing here is imported by ``import bonevat``; none of it needs a
browser to be imported."""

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


def three_companion_text(name: str) -> str:
    """A module of bonevat-three by file name (``bonevat-sockets.js``, ``bonevat-lod.js``), as shipped."""
    return resources.files("bonevat.web").joinpath("bonevat-three", name).read_text()


#: The Babylon.js ES module and the fflate build its EXR loading needs, as shipped in the package and
#: copied into every bake's shaders/ (tools/vendor_fflate.py copies fflate at the version
#: package-lock.json pins, with its MIT licence).
BABYLON_MODULE = "bonevat-babylon/bonevat-babylon.js"
FFLATE = "bonevat-babylon/fflate.js"


def babylon_module_text() -> str:
    return resources.files("bonevat.web").joinpath(BABYLON_MODULE).read_text()


def fflate_text() -> str:
    return resources.files("bonevat.web").joinpath(FFLATE).read_text()


#: The part of three.js the viewer imports, shipped in the package (tools/vendor_three.py copies it,
#: at the version package-lock.json pins, with three.js's MIT LICENSE): the npm package's layout.
PACKAGED_THREE = "three"


#: Babylon.js as bonevat's Babylon pages import it, shipped in the package (tools/vendor_babylon.py
#: bundles it, at the versions package-lock.json pins, with Babylon's Apache-2.0 licence): one ES
#: module and the import-map script that sends Babylon's module paths to it.
PACKAGED_BABYLON = "babylon"


def three_has_build(folder: Path) -> bool:
    return (folder / "build" / "three.module.js").exists()


def find_three() -> Path:
    """The three.js folder the viewer serves (``build/three.module.js``, ``examples/jsm/``):
    ``$BONEVAT_THREE`` when set, else the copy shipped in the package."""
    import os

    env = os.environ.get("BONEVAT_THREE")
    return Path(env) if env else web_dir() / PACKAGED_THREE
