"""Rigs at the edge of what is valid glTF still bake and verify: a bone animated to zero scale (a
common way to hide a part) leaves its linear part singular, which no step may invert."""

from __future__ import annotations

import numpy as np
import pytest
from rigs import chain_rig, strip_mesh

from bonevat.bake import BakeOptions, bake
from bonevat.output import write_bake
from bonevat.verify import verify


@pytest.fixture(scope="module")
def vanishing(tmp_path_factory):
    """The chain rig with normals, its last joint scaled from 1 to 0 over the clip."""
    b, nodes = chain_rig(3)
    mesh = b.doc["meshes"][0]["primitives"][0]
    v = 3
    normals = np.tile([1.0, 0.0, 0.0], (v, 1))
    joints = np.zeros((v, 4), int)
    joints[:, 0] = np.arange(v)
    weights = np.zeros((v, 4))
    weights[:, 0] = 1
    prim = strip_mesh(b, joints, weights, extra={"NORMAL": b.accessor(normals)})
    mesh["attributes"] = prim["attributes"]
    b.animation("vanish", [(nodes[2], "scale", "LINEAR", np.array([0.0, 1.0]), [[1, 1, 1], [0, 0, 0]])])
    path = tmp_path_factory.mktemp("vanish") / "vanish.glb"
    path.write_bytes(b.glb())
    return path


@pytest.mark.parametrize("mode", ["lbs", "matrix", "dqs", "vertex"])
def test_a_bone_scaled_to_zero_bakes_and_verifies(vanishing, tmp_path, mode):
    out = write_bake(bake(vanishing, BakeOptions(mode=mode, precision="float")), tmp_path / mode)
    report = verify(out)
    figures = report.overall()
    assert np.isfinite(figures["max_rel_error"])
    if mode in ("matrix", "vertex"):  # both hold a collapsing bone exactly
        assert report.passed
