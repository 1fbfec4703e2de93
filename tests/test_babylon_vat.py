"""The side-by-side harness's Babylon figures are Babylon's: its own VertexAnimationBaker texture and
BakedVertexAnimationManager shader, run in headless Chromium on CesiumMan loaded by Babylon's glTF
loader, skinned positions read back from a float render target (tests/browser/babylon_vat.js), are
the rig's own positions (the glTF spec in float64) at the frame the manager picks.

Tolerance, float texture: Babylon composes each bone's matrix in float32 (its Matrix class holds a
Float32Array) along the joint chain, the baker stores it as RGBA32F, and the shader sums four
weighted matrices and applies them in float32. Each step rounds by at most 2^-24 of the largest
coordinate involved (≤ the mesh's extent, itself ≤ its diagonal); a chain of up to ~30 matrix
products of 4 terms each plus the 4-term skinning sum bounds the error by ~35 × 4 × 2^-24 ≈ 8.3e-6
of the diagonal: 1e-5 of the diagonal. The rig itself is float64 (its rounding is negligible).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, asset, need_tool

from bonevat.web.browser import browser_note

FLOAT32_TOLERANCE = 1e-5
RATE = 30.0  # fps of the Babylon bake here: frames 1/30 s apart, so that half a frame moves the rig


@pytest.fixture(scope="module")
def cesium_readback():
    from bonevat.web.browser import browser_available

    ok, why = browser_available(ROOT)
    need_tool(ok, f"headless chromium + npm playwright-core (bash tools/install_browser.sh; npm ci): {why}")
    from babylon_readback import Rig, read_babylon

    glb = asset("CesiumMan")
    duration = 2.0
    frames = int(duration * RATE) + 1
    clips = [{"name": "", "index": 0, "rate": RATE, "frames": frames}]
    ks = [1, 17, frames - 2]  # frame 0 is the clip's still start: from 1 on the rig moves
    # a quarter past frame k (the manager floors it to k) and halfway to k + 1 (still k: no blend)
    cases = [(0, (k + 0.25) / RATE) for k in ks] + [(0, (k + 0.5) / RATE) for k in ks]
    rb = read_babylon(glb, clips, cases)
    rig = Rig(glb, rb.meshes)
    return rb, rig, ks, frames


def test_babylon_bake_holds_its_documented_layout(cesium_readback):
    """The baker's texture: (bones + 1) × 4 RGBA32F texels per frame (a 4×4 matrix per bone and one
    identity), one row per frame (BakedVertexAnimation/vertexAnimationBaker.ts)."""
    rb, rig, _, frames = cesium_readback
    # Babylon keeps the glTF primitive's vertices in their order (the readback's texel i is vertex i)
    assert [m["vertices"] for m in rb.meshes] == [p.shape[1] for p in rig.positions(0, [0.0])]
    assert rb.width == (rb.bones + 1) * 4 and rb.height == frames
    assert rb.bytes == rb.width * rb.height * 16
    noisy = [c for c in rb.console if c["type"] in ("error", "warning") and not browser_note(c["text"])]
    assert not noisy, noisy


def test_babylon_vat_read_back_is_the_rig_at_the_frame_it_picks(cesium_readback):
    """Within float32 rounding of the rig at frame k / rate, a quarter past k and halfway to k + 1
    (BakedVertexAnimationManager floors the frame); halfway, the rig itself has moved on by far
    more than the tolerance, so a readback that interpolated, lagged or read the wrong row fails."""
    rb, rig, ks, _ = cesium_readback
    (diag,) = rig.diagonals()
    at_frames = rig.positions(0, np.array(ks) / RATE)[0]
    halfway = rig.positions(0, (np.array(ks) + 0.5) / RATE)[0]
    n = len(ks)
    for i, k in enumerate(ks):
        for got in (rb.positions[i][0], rb.positions[n + i][0]):
            err = np.linalg.norm(got - at_frames[i], axis=1).max() / diag
            assert err <= FLOAT32_TOLERANCE, (k, err)
        moved = np.linalg.norm(halfway[i] - at_frames[i], axis=1).max() / diag
        assert moved > 10 * FLOAT32_TOLERANCE, (k, moved)
