"""The row origin of the bone texture is a switch of every shader (``BV_ROW_ORIGIN_TOP``): an engine
that stores the EXR bottom-up (three.js's EXRLoader, Unity) reads the same texels with it off."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import asset
from test_shaders import LANGUAGES, POSITION_REL, _gpu, _inputs

from bonevat.bake import BakeOptions, bake
from bonevat.decode import evaluate
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake
from bonevat.shaders import specialize
from bonevat.shaders.compute import WORKGROUP, glsl_kernel, hlsl_kernel, wgsl_kernel


def test_every_language_declares_the_row_origin(baked_assets):
    meta = read_bake(baked_assets["CesiumMan"][1]).meta
    for language in LANGUAGES:
        text = specialize(language, meta)
        assert "BV_ROW_ORIGIN_TOP" in text, language
        assert (
            f"BV_TEXTURE_ROWS{': i32' if language == 'wgsl' else ''} = {meta['texture']['height']};" in text
        )


@pytest.mark.parametrize("mode", ["lbs", "dqs"])
def test_bottom_up_texture_with_the_row_origin_off_matches_the_decoder(tmp_path, mode):
    _gpu()
    from bonevat.gpu.compute import run_compute
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    files = read_bake(write_bake(bake(asset("CesiumMan"), BakeOptions(mode=mode)), tmp_path / mode))
    meta = files.meta
    inputs = _inputs(files)
    count = len(inputs[0])
    dtype = np.float16 if meta["precision"] == "half" else np.float32
    upside_down = np.ascontiguousarray(files.texture.image[::-1].astype(dtype))
    diag = meta["meshes"]["items"][0]["diagonal"]
    t = 1.3 * meta["clips"][0]["duration"] + 0.01  # past the end: the loop wraps
    want, _ = evaluate(files, 0, t, loop=True)
    kernels = {
        "wgsl": lambda: wgsl_kernel(meta, True, row_origin_top=False),
        "glsl": lambda: compile_glsl(glsl_kernel(meta, True, row_origin_top=False)),
        "hlsl": lambda: compile_hlsl(hlsl_kernel(meta, True, row_origin_top=False), "main"),
    }
    for language, code in kernels.items():
        pos, _, _ = run_compute(
            code(),
            "main",
            storage_in=inputs,
            storage_out=[((count, 4), np.float32)] * 3,
            uniform=np.array([t, 0, 1, count], np.float32).tobytes(),
            texture=upside_down,
            workgroups=-(-count // WORKGROUP),
        )
        rel = np.linalg.norm(pos[:, :3] - want, axis=1).max() / diag
        assert rel <= POSITION_REL, (language, rel)
