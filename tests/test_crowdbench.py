"""The crowd benchmark's side-by-side run (cross-fade and influence LOD interleaved) and a screenshot
check of ``bonevat preview --fade``: the rendered crowd before a fade is the crowd on clip A, after
it the crowd on clip B, and in between neither."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import asset
from test_shaders import _gpu

from bonevat.bake import BakeOptions, bake
from bonevat.output import write_bake

ROOT = Path(__file__).resolve().parents[1]
FADE = (0.2, 0.3)  # fade start and length, scene seconds


@pytest.fixture(scope="module")
def soldier(tmp_path_factory):
    return write_bake(bake(asset("Soldier"), BakeOptions(mode="lbs")), tmp_path_factory.mktemp("cb"))


def _shot(folder, a, b, time):
    from bonevat.render.preview import PreviewOptions, render

    options = PreviewOptions(count=4, width=96, height=64, time=time, fade=(a, b, *FADE))
    (frame,) = render(folder, options)
    return frame[..., :3].astype(int)


def _changed(x, y):
    """Pixels whose colour differs by more than one 8-bit level in some channel (one level: the
    rounding of a shade computed from a normal that differs in its last float32 bit)."""
    return int((np.abs(x - y).max(axis=2) > 1).sum())


def test_preview_fade_screenshots_are_clip_a_then_clip_b(soldier):
    _gpu()
    before, mid, after = FADE[0] - 0.1, FADE[0] + FADE[1] / 2, FADE[0] + FADE[1] + 0.4
    # weight 0: a·(1 − 0) + b·0 is a exactly, so the frame is the Idle crowd's, pixel for pixel
    assert _changed(_shot(soldier, "Idle", "Run", before), _shot(soldier, "Idle", "Idle", before)) == 0
    # weight 1: a + (b − a)·1 may miss b by an ulp, a shift of ~1e-7 m against pixels of ~5 cm: a
    # silhouette pixel flips with odds of ~1e-6, so two flips over the whole frame is generous
    assert _changed(_shot(soldier, "Idle", "Run", after), _shot(soldier, "Run", "Run", after)) <= 2
    # halfway the crowd is in neither pose (Idle stands, Run strides: whole limbs move)
    fading = _shot(soldier, "Idle", "Run", mid)
    silhouette = int((np.abs(fading - fading[0, 0]).max(axis=2) > 1).sum())
    assert silhouette > 100, "the crowd is not in the frame"
    for clip in ("Idle", "Run"):
        assert _changed(fading, _shot(soldier, clip, clip, mid)) > 0.25 * silhouette, clip


def test_bench_crowd_interleave_writes_both_sections(tmp_path):
    """A tiny --interleave run: both sections, the plain draw at ratio 1, a rerun's sections replaced
    and the rest of the file kept."""
    _gpu()
    doc = tmp_path / "bench.md"
    stale = "## Crowd cross-fades: clip transitions against the single-clip draw\n\nstale\n"
    doc.write_text("# Benchmarks\n\n" + stale + "\n## Other\n\nkept\n")
    cmd = [sys.executable, str(ROOT / "bench" / "bench_crowd.py"), "--interleave", "--asset", "Soldier"]
    cmd += ["--counts", "10", "--modes", "lbs", "--fade", "Idle:Run:0.3", "--lods", "4,1", "--rounds", "2"]
    subprocess.run([*cmd, "--write", str(doc)], check=True, capture_output=True, timeout=600)
    text = doc.read_text()
    assert "stale" not in text and "\n## Other\n\nkept\n" in text
    fade, _, lod = text.partition("## Influence LOD")
    assert text.count("## Crowd cross-fades") == 1 and lod
    assert "| 10 | lbs | single clip Idle |" in fade and "| 10 | lbs | cross-fade Idle → Run |" in fade
    assert "| 10 | lbs | 1 influence |" in lod and "lbs | cross-fade" not in lod
    rows = {line.split(" | ")[2]: line for line in fade.splitlines() if line.startswith("| 10 | lbs |")}
    assert "| 1.00 (1.00–1.00) |" in rows["single clip Idle"]  # each round's plain draw over itself
    assert "| 1.00 (1.00–1.00) |" not in rows["cross-fade Idle → Run"]
