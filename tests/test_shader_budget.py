"""The shaders' cost budget (issue 13, "a leaner shader"), measured as ``bonevat shader-stats`` does
(the demo creature's bakes, glslang, ``spirv-opt --loop-unroll -O``, function bodies counted): with
frame interpolation, ``lbs`` at most 200 SPIR-V instructions and 16 texel fetches per vertex,
``dqs`` at most 180, ``matrix`` at most 230, in GLSL; each HLSL count within 5% of its GLSL one.
Those budgets hold for bakes with even frames; the demo's own bake has clips in sections
(docs/frame-rates.md), whose lookup is measured beside them."""

from __future__ import annotations

import shutil

import pytest
from conftest import need_tool

from bonevat.bake import BakeOptions, bake
from bonevat.demo import creature_glb
from bonevat.io.metadata import build_metadata
from bonevat.shaders.stats import even_frames

#: mode → (most SPIR-V instructions, most texel fetches or None: the issue sets none) of the
#: interpolated GLSL vertex stage
BUDGET = {"lbs": (200, 16), "dqs": (180, None), "matrix": (230, None)}
#: HLSL may differ from GLSL by this fraction of the GLSL count
HLSL_SPREAD = 0.05
#: What finding a clip's section may add to a vertex stage with up to 8 sections a clip (the demo's
#: strike has 8), counted per SPIR-V instruction: the clip's keys as one matrix (the copy glslang
#: makes of a constant table to index it, its store, access chain and load: 4; its two columns: 2),
#: x splatted (1), two steps, their sum and one dot (4), the count as an int and the row's index
#: (3), the row (copy, store, access chain, load: 4), its two values (2) and one multiply-add (1):
#: 21, and no texel fetch
SECTION_INSTRUCTIONS = 21


@pytest.fixture(scope="module")
def metas(tmp_path_factory):
    from bonevat.gpu.spirv import glslang_available

    ok, why = glslang_available()
    need_tool(ok, f"glslangValidator (apt install glslang-tools): {why}")
    need_tool(shutil.which("spirv-opt") is not None, "spirv-opt (apt install spirv-tools)")
    src = tmp_path_factory.mktemp("budget") / "creature.glb"
    src.write_bytes(creature_glb())
    return {m: build_metadata(bake(src, BakeOptions(mode=m)), {"texture": "", "meshes": ""}) for m in BUDGET}


@pytest.mark.parametrize("mode", sorted(BUDGET))
def test_frames_in_sections_fetch_nothing_more(metas, mode):
    from bonevat.shaders.stats import _glsl, _hlsl, _measure

    assert any("sections" in c for c in metas[mode]["clips"])  # the demo's strike and sway are
    for build in (_glsl, _hlsl):
        even_fetches, even = _measure(build(even_frames(metas[mode]), True))
        fetches, sectioned = _measure(build(metas[mode], True))
        assert fetches == even_fetches and 0 < sectioned - even <= SECTION_INSTRUCTIONS, (even, sectioned)


@pytest.mark.parametrize("mode", sorted(BUDGET))
def test_interpolated_shader_is_within_the_budget(metas, mode):
    from bonevat.shaders.stats import _glsl, _hlsl, _measure

    most_instructions, most_fetches = BUDGET[mode]
    meta = even_frames(metas[mode])
    glsl_fetches, glsl = _measure(_glsl(meta, True))
    hlsl_fetches, hlsl = _measure(_hlsl(meta, True))
    assert glsl_fetches == hlsl_fetches, (glsl_fetches, hlsl_fetches)
    if most_fetches is not None:
        assert glsl_fetches <= most_fetches, glsl_fetches
    assert glsl <= most_instructions, glsl
    assert abs(hlsl - glsl) <= HLSL_SPREAD * glsl, (glsl, hlsl)
