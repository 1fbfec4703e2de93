"""A bake with mesh LODs for the stadium tests and bench: the bake's own ``--lods`` (meshoptimizer's
simplifyWithAttributes, bonevat.lod), and ``mesh_lods.switch`` either as the bake measured it
(bonevat.lod.switch; minutes on a small machine) or planted (given rows, for a test of the
consumer that must not depend on the measured figures; the bake's measurement is then skipped).
"""

from __future__ import annotations

import json
from pathlib import Path

from bonevat.bake import bake
from bonevat.baked import BakeOptions
from bonevat.output import write_bake

FRACTIONS = (0.5, 0.2, 0.05)


def lod_bake(source: Path, folder: Path, rows: list[dict] | None = None, fractions=FRACTIONS) -> Path:
    """``source`` baked with mesh LODs at ``fractions`` (soft locks) into ``folder``. Switch rows:
    ``rows`` when given (planted, for the contract's reference screen), else those the bake
    measured and wrote."""
    options = BakeOptions(lods=tuple(fractions), lod_lock="soft")
    if rows is None:
        result = bake(source, options)
    else:  # the planted rows replace the bake's measurement (minutes here): skip it
        from unittest import mock

        with mock.patch("bonevat.bake.with_lod_errors", lambda r: r):
            result = bake(source, options)
    out = write_bake(result, folder)
    meta = json.loads((out / "bonevat.json").read_text())
    if rows is not None:
        meta["mesh_lods"]["switch"] = {"resolution": 1080, "fov_degrees": 60.0, "pixels": 1.0, "rows": rows}
    elif "switch" not in meta["mesh_lods"]:
        raise RuntimeError(f"{out}: the bake wrote no mesh_lods.switch")
    (out / "bonevat.json").write_text(json.dumps(meta, indent=2) + "\n")
    return out
