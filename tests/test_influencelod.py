"""Influence LOD: shaders built with BV_INFLUENCES 4, 2 or 1 skin with the strongest influences of
each vertex, renormalised, as :func:`bonevat.decode.keep_influences` specifies; the bake records
each LOD's error per mesh; verify and shader-stats measure the LODs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ASSET_NAMES, asset
from test_shaders import NORMAL_ABS, POSITION_REL, _gpu, _inputs

from bonevat.bake import BakeOptions, bake
from bonevat.combine import combine
from bonevat.decode import INFLUENCE_LODS, evaluate, keep_influences, unpack_influences
from bonevat.encode.layout import influence_layout_for
from bonevat.encode.skin import quantize_weights
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake
from bonevat.shaders.compute import WORKGROUP, glsl_kernel, hlsl_kernel, wgsl_kernel
from bonevat.stages.skins import encode_meshes

MODES = ("lbs", "matrix", "dqs")
LANGUAGES = ("wgsl", "glsl", "hlsl")
PARITY_ASSETS = ("CesiumMan", "Soldier")
#: float32 epsilon: renormalising k ≤ 3 weights costs ≤ k − 1 roundings in the sum and one in the
#: division, each ≤ ½ ulp of a value ≤ 1, so the kept weights sum to 1 within 2 ulps.
F32_EPS = float(np.finfo(np.float32).eps)


# --- the encoding: influences are stored strongest first -------------------------------------------


@pytest.mark.parametrize("bits", [8, 16])
def test_quantised_weights_keep_the_strongest_first_order(bits):
    """Largest-remainder rounding never swaps two weights: for a ≥ b, floor(a) ≥ floor(b), and when
    the floors are equal a's remainder ranks first. Random sorted weights, with near-ties."""
    rng = np.random.default_rng(7)
    w = -np.sort(-rng.dirichlet(np.ones(4) * 0.7, size=20000), axis=1)
    tie = rng.random(len(w)) < 0.3  # make w1 and w2 equal up to a fraction of a quantisation step
    w[tie, 2] = w[tie, 1] - rng.random(tie.sum()) * 0.3 / (2**bits - 1)
    w[tie] /= w[tie].sum(axis=1, keepdims=True)
    w = -np.sort(-w, axis=1)
    q = quantize_weights(w, bits).astype(np.int64)
    assert np.all(np.diff(q, axis=1) <= 0)
    # the check can fail: unsorted input quantises unsorted
    assert np.any(np.diff(quantize_weights(w[:, ::-1], bits).astype(np.int64), axis=1) > 0)


@pytest.mark.parametrize("name", ASSET_NAMES)
def test_every_shared_asset_stores_its_influences_strongest_first(name):
    """The stored weights, w3 = 1 − (w0 + w1 + w2) included, are non-increasing on every vertex, so
    the strongest k influences are the first k (what the shaders and the decoder keep)."""
    character = combine([asset(name)])
    layout = influence_layout_for(character.skeleton.count)
    meshes, _, _ = encode_meshes(character, layout)
    for mesh in meshes:
        for p in mesh.primitives:
            c = p.attributes["COLOR_0"].astype(np.int64)
            q = np.concatenate([c[:, :3], 255 - c[:, :3].sum(axis=1, keepdims=True)], axis=1)
            assert np.all(np.diff(q, axis=1) <= 0), mesh.name


# --- the decoder: the specification ----------------------------------------------------------------


def _some_influences():
    rng = np.random.default_rng(3)
    w = -np.sort(-rng.dirichlet(np.ones(4), size=5000), axis=1)
    q = quantize_weights(w, 8)
    color = np.concatenate([q[:, :3], rng.integers(0, 128, (len(q), 1)).astype(np.uint8)], axis=1)
    uv1 = rng.integers(0, 2048, (len(q), 2)).astype(np.float32)
    return unpack_influences(color, uv1, None, "compact7")


def test_keep_influences_renormalises_the_first_k():
    bones, w = _some_influences()
    b4, w4 = keep_influences(bones, w, 4)
    assert b4 is bones and w4 is w
    for k in (2, 1):
        bk, wk = keep_influences(bones, w, k)
        assert bk.shape == wk.shape == (len(w), k) and wk.dtype == np.float32
        np.testing.assert_array_equal(bk, bones[:, :k])
        assert np.abs(wk.sum(axis=1, dtype=np.float64) - 1.0).max() <= 2 * F32_EPS
        # the ratios between kept weights are those stored
        if k == 2:
            np.testing.assert_allclose(wk[:, 1] * w[:, 0], wk[:, 0] * w[:, 1], rtol=4 * F32_EPS)
    assert np.all(keep_influences(bones, w, 1)[1] == 1.0)
    with pytest.raises(ValueError):
        keep_influences(bones, w, 3)


@pytest.fixture(scope="module")
def lod_bakes(tmp_path_factory):
    root = tmp_path_factory.mktemp("lod-bakes")
    return {
        (name, mode): write_bake(bake(asset(name), BakeOptions(mode=mode)), root / f"{name}-{mode}")
        for name in PARITY_ASSETS
        for mode in MODES
    }


# --- lavapipe parity: every language, mode and influence count against the decoder ----------------


def _kernel(language, meta, influences):
    from bonevat.gpu.spirv import compile_glsl, compile_hlsl

    if language == "wgsl":
        return wgsl_kernel(meta, influences=influences)
    if language == "glsl":
        return compile_glsl(glsl_kernel(meta, influences=influences))
    return compile_hlsl(hlsl_kernel(meta, influences=influences), "main")


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", PARITY_ASSETS)
def test_influence_lods_match_the_decoder_on_lavapipe(lod_bakes, name, mode):
    """WGSL, GLSL and HLSL built with BV_INFLUENCES 4, 2 and 1 skin every vertex as
    decode.evaluate(influences=k) does, within the parity tolerances of tests/test_shaders.py; and
    the LODs differ from each other by more than that tolerance, so a shader that ignored
    BV_INFLUENCES would fail."""
    _gpu()
    from bonevat.gpu.compute import run_compute

    files = read_bake(lod_bakes[name, mode])
    meta = files.meta
    inputs = _inputs(files)
    count = len(inputs[0])
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    diag = np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])
    has_normal = np.linalg.norm(inputs[1][:, :3], axis=1) > 0.5
    clip = meta["clips"][0]
    t = 0.37 * clip["duration"]
    uniform = np.array([t, 0, 1.0, count], np.float32).tobytes()
    want = {k: evaluate(files, 0, t, loop=True, normals=True, influences=k) for k in INFLUENCE_LODS}
    for k in (2, 1):
        assert (np.linalg.norm(want[k][0] - want[4][0], axis=1) / diag).max() > 10 * POSITION_REL
    for language in LANGUAGES:
        for k in INFLUENCE_LODS:
            pos, nrm, _ = run_compute(
                _kernel(language, meta, k),
                "main",
                storage_in=inputs,
                storage_out=[((count, 4), np.float32)] * 3,
                uniform=uniform,
                texture=image,
                workgroups=-(-count // WORKGROUP),
            )
            rel = np.linalg.norm(pos[:, :3] - want[k][0], axis=1) / diag
            assert rel.max() <= POSITION_REL, (language, k, rel.max())
            n_err = np.abs(nrm[has_normal, :3] - want[k][1][has_normal]).max()
            assert n_err <= NORMAL_ABS, (language, k, n_err)


# --- shader-stats: fewer influences fetch fewer texels ---------------------------------------------


def test_lod_shaders_fetch_only_the_kept_influences(lod_bakes):
    """From compiled, unrolled SPIR-V: BV_INFLUENCES k fetches k influences' texels (once per
    blended frame; the pivots are shader constants) and fewer instructions than 2k; the
    rows are those committed in docs/shader-stats.md."""
    _gpu()
    from conftest import ROOT

    from bonevat.encode.layout import TEXEL_LAYOUTS
    from bonevat.shaders.stats import lod_stats

    metas = {m: json.loads((lod_bakes["CesiumMan", m] / "bonevat.json").read_text()) for m in MODES}
    rows = lod_stats(metas)
    committed = (ROOT / "docs" / "shader-stats.md").read_text()
    by = {(r["shader"], r["language"], r["interpolation"], r["influences"]): r for r in rows}
    for r in rows:
        spec = TEXEL_LAYOUTS[r["shader"].split()[1]]
        frames = 2 if r["interpolation"] else 1
        assert r["fetches"] == r["influences"] * spec.texels_per_bone * frames, r
        if r["influences"] < 4:
            more = by[r["shader"], r["language"], r["interpolation"], 2 * r["influences"]]
            assert r["instructions"] < more["instructions"], (r, more)
        assert (
            f"| {r['shader']} | {r['language']} | {r['influences']} | "
            f"{'yes' if r['interpolation'] else 'no'} | {r['fetches']} |" in committed
        ), r


# --- the bake's figures and verify --influences ----------------------------------------------------


@pytest.fixture(scope="module")
def cesium_lbs(lod_bakes):
    return lod_bakes["CesiumMan", "lbs"]


def test_bake_records_each_mesh_lod_error(cesium_lbs):
    """meshes.items[].lod_error: the full skin's is its fit error (tiny for lbs on CesiumMan), and
    fewer influences err more."""
    meta = json.loads((cesium_lbs / "bonevat.json").read_text())
    for item in meta["meshes"]["items"]:
        lod = item["lod_error"]
        assert set(lod) == {"4", "2", "1"}
        for k in lod:
            assert 0.0 <= lod[k]["p99"] <= lod[k]["max"]
        assert lod["4"]["max"] <= lod["2"]["max"] <= lod["1"]["max"]
        assert lod["1"]["max"] > 100 * max(lod["4"]["max"], 1e-9)


@pytest.mark.parametrize("k", [2, 1])
def test_verify_with_fewer_influences_agrees_with_the_bake(cesium_lbs, k):
    """verify --influences k measures the LOD against the rig (all source influences, float64); the
    bake measured it against the rig's transforms with the stored weights, from the unrounded
    texels. Per mesh the two maxima differ by at most what separates the references (verify's
    influences and weights steps of the full skin) plus the texture's rounding and frame blending
    (precision and interpolation steps, the latter nil at the sampled frames)."""
    from bonevat.verify import verify

    full = verify(cesium_lbs, midpoints=False).to_dict()
    lod = verify(cesium_lbs, midpoints=False, influences=k).to_dict()
    assert lod["influences"] == k and full["influences"] == 4
    meta = json.loads((cesium_lbs / "bonevat.json").read_text())

    def per_mesh(d, key):
        return {
            m["name"]: max(key(c_m) for c in d["clips"] for c_m in c["meshes"] if c_m["name"] == m["name"])
            for m in d["clips"][0]["meshes"]
        }

    v_k = per_mesh(lod, lambda m: m["max_rel_error"])
    gap = per_mesh(full, lambda m: m["sources"]["influences"] + m["sources"]["weights"])
    prec = per_mesh(lod, lambda m: m["sources"]["precision"] + m["sources"]["interpolation"])
    for item in meta["meshes"]["items"]:
        name, baked = item["name"], item["lod_error"][str(k)]["max"]
        slack = gap[name] + prec[name]
        print(f"{name} k={k}: verify {v_k[name]:.4e} bake {baked:.4e} slack {slack:.2e}")
        assert abs(v_k[name] - baked) <= slack, (name, v_k[name], baked, slack)
        assert v_k[name] > full["max_rel_error"]  # the LOD is what verify reports


def test_verify_refuses_other_influence_counts(cesium_lbs):
    from bonevat.errors import InputError
    from bonevat.verify import verify

    with pytest.raises(InputError):
        verify(cesium_lbs, midpoints=False, influences=3)


@pytest.mark.parametrize("k", [2, 1])
def test_lod_shaders_compile_as_engines_use_them(lod_bakes, tmp_path, k):
    """The shipped GLSL as a GLSL ES 3.00 (WebGL2) vertex stage and an HLSL vertex stage, with
    BV_INFLUENCES defined ahead of the library as the docs tell engines to."""
    _gpu()
    import shutil
    import subprocess

    from test_shaders import HLSL_VERTEX, _glsl_vertex

    from bonevat.gpu.spirv import compile_hlsl

    out = lod_bakes["Soldier", "lbs"]
    meta = json.loads((out / "bonevat.json").read_text())
    folder = out / meta["shaders"]["folder"]
    glsl = (folder / meta["shaders"]["glsl"]).read_text()
    es = "#version 300 es\nprecision highp float;\nprecision highp int;\nuniform highp sampler2D bv_bones;\n"
    es_file = tmp_path / "lod_es300.vert"
    es_file.write_text(es + f"#define BV_INFLUENCES {k}\n" + glsl + _glsl_vertex(es=True))
    proc = subprocess.run([shutil.which("glslangValidator"), str(es_file)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    hlsl = (folder / meta["shaders"]["hlsl"]).read_text()
    head = f"Texture2D<float4> bv_bones : register(t1);\n#define BV_INFLUENCES {k}\n"
    compile_hlsl(head + hlsl + HLSL_VERTEX, "main", stage="vert")
