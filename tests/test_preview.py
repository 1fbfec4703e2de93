"""The crowd preview: a golden image on lavapipe, and a probe instance against the decoder."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, need_tool
from preview_probe import bake_texture, probe_inputs, probe_wgsl, run_probe

from bonevat.cli import main
from bonevat.decode import evaluate
from bonevat.io.bake_reader import read_bake

GOLDEN = ROOT / "tests" / "golden" / "demo_crowd.png"
#: Rasterisers may differ on edge pixels and in the last bit of shading: the mean over the image
#: stays within one 8-bit step, and at most 0.5% of pixels (silhouette edges) differ by more than
#: an eighth of the range.
MEAN_STEP = 1.0
EDGE_SHARE = 0.005
EDGE_STEP = 32


def _gpu():
    from bonevat.gpu.compute import gpu_available

    ok, why = gpu_available()
    need_tool(ok, f"a wgpu adapter (Mesa lavapipe: apt install mesa-vulkan-drivers): {why}")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    assert main(["demo", "-o", str(out)]) == 0
    return out


def test_preview_matches_the_golden_image(demo, tmp_path, request):
    _gpu()
    from PIL import Image

    from bonevat.render.preview import PreviewOptions, render

    frame = render(demo, PreviewOptions(count=9, width=192, height=128, time=0.4))[0][..., :3]
    if request.config.getoption("--regen-golden"):
        Image.fromarray(frame).save(GOLDEN)
        pytest.skip("golden image rewritten")
    golden = np.asarray(Image.open(GOLDEN).convert("RGB"))
    diff = np.abs(frame.astype(int) - golden.astype(int))
    if diff.mean() > MEAN_STEP or (diff.max(axis=2) > EDGE_STEP).mean() > EDGE_SHARE:
        Image.fromarray(np.clip(diff * 4, 0, 255).astype(np.uint8)).save(tmp_path / "diff.png")
        Image.fromarray(frame).save(tmp_path / "render.png")
        pytest.fail(f"preview differs from {GOLDEN.name}: mean {diff.mean():.2f}, see {tmp_path}/diff.png")
    # and the crowd is actually there: the image is not just the background
    assert (np.abs(frame.astype(int) - frame[0, 0].astype(int)).max(axis=2) > EDGE_STEP).mean() > 0.02


PROBE = probe_wgsl("preview_world(v, view.params.x)")


def test_probe_instance_vertices_match_the_decoder(demo):
    """The preview's own vertex function, for one instance, against the decoder plus its offset."""
    _gpu()
    from bonevat.render.preview import crowd, mesh_buffers, preview_wgsl

    files = read_bake(demo)
    meta = files.meta
    m = mesh_buffers(files)
    offsets, playback = crowd(meta, 9, seed=0)
    k, scene_time = 7, 1.3
    inputs = probe_inputs(m, [offsets[k], playback[k]])
    got = run_probe(preview_wgsl(meta) + PROBE, inputs, scene_time=scene_time, texture=bake_texture(files))
    clip, start, speed = int(playback[k, 0]), float(playback[k, 1]), float(playback[k, 2])
    want, _ = evaluate(files, clip, (scene_time - start) * speed, loop=True)
    want = want + offsets[k, :3]
    diag = max(item["diagonal"] for item in meta["meshes"]["items"])
    # float32 on both sides, the same arithmetic: as for the shaders against the decoder
    assert np.abs(got - want).max() / diag <= 1e-5


def test_preview_cli_writes_png_and_gif(demo, tmp_path):
    _gpu()
    from PIL import Image

    assert main(["preview", str(demo), "-o", str(tmp_path / "c.png"), "--count", "4", "--size", "96x64"]) == 0
    assert Image.open(tmp_path / "c.png").size == (96, 64)
    assert (
        main(
            [
                "preview",
                str(demo),
                "-o",
                str(tmp_path / "c.gif"),
                "--count",
                "4",
                "--size",
                "96x64",
                "--frames",
                "3",
            ]
        )
        == 0
    )
    assert Image.open(tmp_path / "c.gif").n_frames == 3
    assert main(["preview", str(demo), "-o", str(tmp_path / "c.png"), "--size", "big"]) == 2


def test_compare_shows_rig_vat_and_error_panels(demo, tmp_path):
    _gpu()
    from PIL import Image

    from bonevat.render.compare import reference_crowd
    from bonevat.render.preview import PreviewOptions

    out = tmp_path / "cmp.png"
    assert main(["preview", str(demo), "-o", str(out), "--count", "4", "--size", "96x64", "--compare"]) == 0
    assert Image.open(out).size == (3 * 96, 64)
    # the tint's figures: the rig against the decoder, within what verify measures between frames
    from bonevat.verify import verify

    report = verify(demo)
    bound = max(report.overall("frames")["max_rel_error"], report.overall("midpoints")["max_rel_error"])
    _, _, err, _, _ = reference_crowd(demo, PreviewOptions(count=4, time=0.0))
    # at t = 0 every instance sits at its own offset into its clip: between frames, where the
    # error is frame interpolation's, at most a few times the midpoint figure
    assert np.isfinite(err).all() and err.max() <= 4 * bound


def test_preview_is_quiet_on_a_machine_without_a_desktop_session(demo, tmp_path):
    """No driver or loader chatter on stderr when XDG_RUNTIME_DIR is unset (a CI runner, a server)."""
    _gpu()
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    out = tmp_path / "crowd.png"
    run = subprocess.run(
        [sys.executable, "-m", "bonevat.cli", "preview", str(demo), "-o", str(out), "--count", "4"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert run.stderr == ""
    assert out.exists()
