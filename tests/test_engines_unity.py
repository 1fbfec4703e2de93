"""Unity's Player Settings "Vertex Compression" on a bake's mesh (tests/engine_import/unity.py,
docs/engines/unity.md): glTFast's meshes are readable, so Unity leaves them alone; a non-readable
copy gets the chosen channels stored as FP16. Run through the Unity profile's include on lavapipe
against the decoder, as tests/test_engines.py does: the default channels destroy the parity (the
weights in COLOR, the normals), the index channels alone keep it exactly."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from conftest import asset
from engine_import import unity
from test_engines import _compile, _worst
from test_shaders import NORMAL_ABS, POSITION_REL, _gpu

from bonevat.bake import BakeOptions, bake
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake

#: Half a float16 ulp below 1: the largest rounding error of a value in [0.5, 1) (11 significant
#: bits), and so of any weight in [0, 1] (1.0 itself is exact).
HALF_ULP_BELOW_1 = 2.0**-12


@pytest.fixture(scope="module")
def bakes(tmp_path_factory):
    """CesiumMan (compact7) with 8- and 16-bit weights, and a 130-bone chain (wide11), Unity only."""
    from rigs import chain_rig

    root = tmp_path_factory.mktemp("unity-bakes")
    wide = root / "wide.glb"
    wide.write_bytes(chain_rig(130, length=0.01)[0].glb())
    jobs = {
        "8": (asset("CesiumMan"), {}),
        "16": (asset("CesiumMan"), {"weight_bits": 16}),
        "wide": (wide, {}),
    }
    return {
        k: write_bake(bake(src, BakeOptions(engines=("unity",), **o)), root / k)
        for k, (src, o) in jobs.items()
    }


@cache
def _code(folder):
    """The Unity include of a bake compiled once for this module's tests."""
    return _compile("unity", folder)


def _imported_weights(files, imported):
    """The bones and weights the include decodes from ``imported`` (v flip undone, as it does)."""
    from bonevat.decode import influences_of

    v = imported.vertices
    uv1 = v.uv1.copy()
    uv1[:, 1] = np.float32(1.0) - uv1[:, 1]
    return influences_of(v.color, uv1, None, files.meta["meshes"]["influences"]["layout"])


@pytest.mark.parametrize("bits", ["8", "16"])
def test_default_vertex_compression_breaks_the_weights_and_the_normals(bakes, bits):
    """Unity's default channels (all but Position and TexCoord1) on a non-readable copy: COLOR as
    FP16 keeps every bone index and w0's low bits (round(a · 255) is off by at most 2^-12 · 255 =
    0.06, the low-bit threshold has 0.5 / 255 of room) but moves each weight by up to 2^-12, which
    no decoder undoes: the skinned positions leave the shaders' 1e-5 of the diagonal. 16-bit weights
    are no better off: 2^-12 is 16 of their steps. Normals as FP16 (2^-12 per component) leave the
    normal bound."""
    _gpu()
    files = read_bake(bakes[bits])
    code = _code(bakes[bits])
    exact = unity.import_bake(files)
    squeezed = unity.import_bake(files, vertex_compression=True)
    pos, nrm = _worst(files, code, exact)  # the profile as it ships: glTFast's readable mesh
    assert pos <= POSITION_REL and nrm <= NORMAL_ABS, (pos, nrm)
    pos, nrm = _worst(files, code, squeezed)
    assert pos > POSITION_REL and nrm > NORMAL_ABS, (pos, nrm)

    want_b, want_w = _imported_weights(files, exact)
    got_b, got_w = _imported_weights(files, squeezed)
    assert np.array_equal(got_b, want_b)
    moved = float(np.abs(got_w - want_w).max())
    # w3 = 1 − (w0 + w1 + w2) takes the three others' errors (and float32 rounding of the sum)
    assert 0 < moved <= 3 * HALF_ULP_BELOW_1 + 4 * np.finfo(np.float32).eps, moved
    if bits == "16":
        assert moved > 0.5 / 65535.0  # off the 16-bit grid: the extra bits are lost


def test_the_index_channels_survive_fp16_exactly(bakes):
    """TEXCOORD_1 / TEXCOORD_2 hold integers below 2048 (wide11's i0..i3; compact7's packed
    i1 + 128·… + 1024·e), which glTFast stores as (u, 1 − v): integers in [−2046, 2047], all exact
    in float16 (11 significant bits hold every integer up to 2048). Compressing those channels
    alone changes no input the include reads: the result is bit for bit the uncompressed one."""
    _gpu()
    k = np.arange(2048, dtype=np.float32)
    for values in (k, np.float32(1.0) - k):
        assert np.array_equal(values.astype(np.float16).astype(np.float32), values)
    files = read_bake(bakes["8"])
    code = _code(bakes["8"])
    exact = unity.import_bake(files)
    indices = unity.import_bake(files, vertex_compression={"TexCoord1", "TexCoord2"})
    assert np.array_equal(indices.vertices.uv1, exact.vertices.uv1)
    assert _worst(files, code, indices) == _worst(files, code, exact)


def test_a_wide11_bake_keeps_its_second_index_set_under_the_default(bakes):
    """The default mask compresses TexCoord2, wide11's i2, i3: exact (above). The 130-bone chain
    binds each vertex fully to one bone (weights 1 and 0, exact in FP16) and has no normals, so
    under the default channels it still skins within the shaders' bound: what compression costs a
    bake is its blended weights and its normals, never its indices."""
    _gpu()
    files = read_bake(bakes["wide"])
    assert files.meta["meshes"]["influences"]["layout"] == "wide11"
    imported = unity.import_bake(files, vertex_compression=True)
    assert "TexCoord2" in unity.DEFAULT_VERTEX_COMPRESSION
    assert np.abs(imported.vertices.uv2).max() > 128  # the second set holds indices past compact7's
    pos, _ = _worst(files, _code(bakes["wide"]), imported, normals=False)
    assert pos <= POSITION_REL, pos


def test_position_compression_if_the_user_adds_it_moves_the_rest_pose(bakes):
    """Position is off in Unity's default; switched on, a coordinate x is rounded by up to
    2^-11 · |x| (half an ulp of float16), far past the shaders' bound."""
    _gpu()
    files = read_bake(bakes["8"])
    imported = unity.import_bake(files, vertex_compression={"Position"})
    pos, _ = _worst(files, _code(bakes["8"]), imported, normals=False)
    assert pos > 10 * POSITION_REL, pos
