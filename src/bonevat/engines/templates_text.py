"""Fill an engine template (``engines/templates``) with a bake's values and its skinning library."""

from __future__ import annotations

from importlib import resources

from bonevat import __version__


def render(template: str, meta: dict, library: str, **values: str) -> str:
    text = resources.files("bonevat.engines").joinpath("templates", template).read_text()
    values = {"VERSION": __version__, "NAME": meta["name"], "MODE": meta["mode"], **values}
    for key, value in values.items():
        text = text.replace(f"@{key}@", value)
    return text.replace("@LIBRARY@", library.rstrip("\n"))
