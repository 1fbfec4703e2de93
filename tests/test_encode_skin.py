"""Skin packing: strongest-4 selection, UNORM8 weights, bone indices through float16 UVs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from bonevat.decode import unpack_influences
from bonevat.encode.layout import INFLUENCE_LAYOUTS, influence_layout_for
from bonevat.encode.skin import encode_skin, pack_bone_indices, quantize_weights, strongest_influences
from bonevat.tolerances import HALF_EXACT_INT, UNORM8_STEP


def _through_half(attrs: dict) -> dict:
    """What an engine that stores UVs as float16 hands the shader."""
    return {
        k: (v.astype(np.float16).astype(np.float32) if k.startswith("TEXCOORD") else v)
        for k, v in attrs.items()
    }


def test_every_index_round_trips_in_every_slot_through_float16():
    idx = np.arange(128)
    for slot in range(4):
        bones = np.zeros((128, 4), np.int64)
        bones[:, slot] = idx
        # the other slots sweep too, so every combination of high and low bits of i3 appears
        bones[:, (slot + 1) % 4] = idx[::-1]
        packed = _through_half(encode_skin(bones, np.full((128, 4), 0.25), INFLUENCE_LAYOUTS["compact7"]))
        assert packed["TEXCOORD_1"].max() <= HALF_EXACT_INT - 1
        assert np.all(packed["TEXCOORD_1"] == np.rint(packed["TEXCOORD_1"]))
        got, _ = unpack_influences(packed["COLOR_0"], packed["TEXCOORD_1"], None, "compact7")
        np.testing.assert_array_equal(got, bones)


def test_all_i3_values_with_all_i1_i2_extremes():
    i3 = np.arange(128)
    for i1, i2 in itertools.product([0, 127], [0, 127]):
        bones = np.stack([np.full(128, 5), np.full(128, i1), np.full(128, i2), i3], 1)
        packed = _through_half(encode_skin(bones, np.full((128, 4), 0.25), INFLUENCE_LAYOUTS["compact7"]))
        got, _ = unpack_influences(packed["COLOR_0"], packed["TEXCOORD_1"], None, "compact7")
        np.testing.assert_array_equal(got, bones)


def test_wide_layout_for_large_skeletons_round_trips_through_float16():
    assert influence_layout_for(128).name == "compact7"
    layout = influence_layout_for(129)
    assert layout.name == "wide11"
    bones = np.stack([np.arange(2048), np.arange(2048)[::-1], np.arange(2048) // 2, np.full(2048, 2047)], 1)
    packed = _through_half(encode_skin(bones, np.full((2048, 4), 0.25), layout))
    got, _ = unpack_influences(packed["COLOR_0"], packed["TEXCOORD_1"], packed["TEXCOORD_2"], "wide11")
    np.testing.assert_array_equal(got, bones)
    with pytest.raises(ValueError):
        influence_layout_for(2049)
    with pytest.raises(ValueError):
        pack_bone_indices(np.full((1, 4), 128), INFLUENCE_LAYOUTS["compact7"])


def test_quantized_weights_sum_exactly_and_stay_within_one_step():
    rng = np.random.default_rng(7)
    w = rng.dirichlet(np.full(4, 0.6), size=20000)
    w = -np.sort(-w, axis=1)
    q = quantize_weights(w)
    assert np.all(q.astype(int).sum(1) == 255)
    assert np.all(q[:, :3].astype(int).sum(1) <= 255)
    err = np.abs(q / 255.0 - w)
    assert err.max() < UNORM8_STEP
    # decoded as the GPU does, w3 = 1 - (w0 + w1 + w2) reproduces the fourth stored weight
    _, dec = unpack_influences(
        np.concatenate([q[:, :3], np.zeros((len(q), 1), np.uint8)], 1),
        np.zeros((len(q), 2), np.float32),
        None,
        "compact7",
    )
    assert np.abs(dec - w).max() < UNORM8_STEP + 1e-6
    assert np.all(dec >= -1e-6)


def test_largest_remainder_minimises_the_largest_error():
    """Brute force over every split of 255 near the exact values, on random weights."""
    rng = np.random.default_rng(3)
    for w in rng.dirichlet(np.ones(4), size=200):
        q = quantize_weights(w[None])[0].astype(int)
        base = np.floor(w * 255).astype(int)
        best = min(
            np.abs(np.array(c) / 255 - w).max()
            for c in itertools.product(*[(b, b + 1) for b in base])
            if sum(c) == 255
        )
        assert np.abs(q / 255 - w).max() <= best + 1e-12


def test_strongest_four_are_kept_sorted_and_renormalised():
    bones = np.array([[3, 1, 4, 1, 5, 9, 2, 6]])
    weights = np.array([[0.05, 0.1, 0.3, 0.05, 0.2, 0.15, 0.1, 0.05]])
    b, w, stats = strongest_influences(bones, weights)
    # bone 1 is listed twice (0.1 + 0.05 = 0.15) and merges before ranking
    assert b[0].tolist()[:2] == [4, 5]
    assert set(b[0].tolist()[2:]) == {1, 9}
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-15)
    kept = 0.3 + 0.2 + 0.15 + 0.15
    np.testing.assert_allclose(stats.lost, [1.0 - kept], atol=1e-12)
    assert np.all(np.diff(w[0]) <= 0)


def test_unused_slots_repeat_the_first_bone_with_zero_weight():
    b, w, _ = strongest_influences(np.array([[7, 2]]), np.array([[1.0, 0.0]]))
    assert b[0].tolist() == [7, 7, 7, 7]
    assert w[0].tolist() == [1.0, 0.0, 0.0, 0.0]


def test_sixteen_bit_weights_sum_exactly_and_keep_the_alpha_index_decodable():
    rng = np.random.default_rng(11)
    w = -np.sort(-rng.dirichlet(np.full(4, 0.6), size=5000), axis=1)
    q = quantize_weights(w, bits=16)
    assert q.dtype == np.uint16 and np.all(q.astype(np.int64).sum(1) == 65535)
    assert np.abs(q / 65535.0 - w).max() < 1.0 / 65535.0
    bones = np.stack([np.arange(128), np.arange(128)[::-1], np.zeros(128, int), np.full(128, 77)], 1)
    packed = _through_half(
        encode_skin(bones, np.full((128, 4), 0.25), INFLUENCE_LAYOUTS["compact7"], bits=16)
    )
    assert packed["COLOR_0"].dtype == np.uint16
    got, dec = unpack_influences(packed["COLOR_0"], packed["TEXCOORD_1"], None, "compact7")
    np.testing.assert_array_equal(got, bones)
    # the shaders' own alpha decode, i0 = round(a · 255), holds for a = i0 · 257 / 65535
    a = packed["COLOR_0"][:, 3].astype(np.float32) / np.float32(65535)
    np.testing.assert_array_equal(np.floor(a * np.float32(255) + np.float32(0.5)), bones[:, 0])
    np.testing.assert_allclose(dec, 0.25, atol=1.0 / 65535.0)


def _compact7_before(color: np.ndarray, uv1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """compact7's decode before w0's low bits, as it was written then (the reference old bakes keep)."""
    c = color.astype(np.float32) / np.float32(np.iinfo(color.dtype).max)
    w = np.empty((len(color), 4), dtype=np.float32)
    w[:, :3] = c[:, :3]
    w[:, 3] = np.float32(1.0) - (c[:, 0] + c[:, 1] + c[:, 2])
    x, y = uv1[:, 0].astype(np.float32), uv1[:, 1].astype(np.float32)
    hx, hy = np.floor(x / 128.0), np.floor(y / 128.0)
    i0 = np.rint(c[:, 3] * np.float32(255.0))
    bones = np.stack([i0, x - 128.0 * hx, y - 128.0 * hy, 16.0 * hx + hy], axis=1)
    return bones.astype(np.int64), w


@pytest.mark.parametrize("bits", [8, 16])
def test_bakes_without_w0s_low_bits_decode_exactly_as_before(bits):
    """Alpha ≤ 127 and TEXCOORD_1.x < 1024 (every bake before the low bits, and every 16-bit bake):
    the same bones and bit-for-bit the same float32 weights as the decode of before."""
    rng = np.random.default_rng(17)
    v = 20000
    bones = rng.integers(0, 128, size=(v, 4))
    top = 2**bits - 1
    q = rng.integers(0, top // 3 + 1, size=(v, 3))
    alpha = bones[:, 0] * (257 if bits == 16 else 1)
    dtype = np.uint8 if bits == 8 else np.uint16
    color = np.concatenate([q, alpha[:, None]], axis=1).astype(dtype)
    uv1 = pack_bone_indices(bones, INFLUENCE_LAYOUTS["compact7"])["TEXCOORD_1"]
    assert uv1[:, 0].max() < 1024
    got_b, got_w = unpack_influences(color, uv1, None, "compact7")
    want_b, want_w = _compact7_before(color, uv1)
    np.testing.assert_array_equal(got_b, want_b)
    np.testing.assert_array_equal(got_w, want_w)
    if bits == 16:  # a 16-bit bake writes no low bits
        packed = encode_skin(bones, np.full((v, 4), 0.25), INFLUENCE_LAYOUTS["compact7"], bits=16)
        assert packed["TEXCOORD_1"][:, 0].max() < 1024 and packed["COLOR_0"][:, 3].max() <= 127 * 257


def test_w0s_low_bits_round_trip_with_every_index_through_float16():
    """Every low-bit value e with every index in every slot (i3's high bits beside bit 10 of x):
    the indices come back exact and w0 = r + e / 1020, w1 = g − e / 1020 within float32 rounding
    (one rounding of e / 1020 and one of the sum: 2 ulps of 1), w3 = 1 − (r + g + b) unchanged."""
    layout = INFLUENCE_LAYOUTS["compact7"]
    assert layout.w0_low_bits == 2 and layout.w0_steps == 4
    idx = np.arange(128)
    eps = float(np.finfo(np.float32).eps)
    for e, slot in itertools.product(range(4), range(4)):
        bones = np.zeros((128, 4), np.int64)
        bones[:, slot] = idx
        bones[:, (slot + 1) % 4] = idx[::-1]
        counts = np.tile(np.array([[100, 90, 40, 25]], np.uint8), (128, 1))
        low = np.full(128, e)
        packed = _through_half(encode_skin(bones, None, layout, 8, counts, low))
        assert packed["TEXCOORD_1"].max() <= HALF_EXACT_INT - 1
        got, w = unpack_influences(packed["COLOR_0"], packed["TEXCOORD_1"], None, "compact7")
        np.testing.assert_array_equal(got, bones)
        want = np.array([(400 + e) / 1020, (360 - e) / 1020, 40 / 255, 25 / 255])
        np.testing.assert_allclose(w, np.broadcast_to(want, w.shape), rtol=0, atol=2 * eps)
        assert np.all((packed["COLOR_0"][:, 3] >> 7) == (e & 1))
        assert np.all((packed["TEXCOORD_1"][:, 0].astype(np.int64) >> 10) == (e >> 1))


def test_w0s_low_bits_are_refused_where_they_cannot_be_stored():
    bones = np.zeros((2, 4), np.int64)
    counts = np.array([[200, 55, 0, 0], [255, 0, 0, 0]], np.uint8)
    compact = INFLUENCE_LAYOUTS["compact7"]
    with pytest.raises(ValueError, match="w1, which is 0"):  # w1 = g − e / 1020 would be negative
        encode_skin(bones, None, compact, 8, counts, np.array([1, 1]))
    with pytest.raises(ValueError, match="low bits"):
        encode_skin(bones, None, INFLUENCE_LAYOUTS["wide11"], 8, counts, np.array([1, 0]))
    with pytest.raises(ValueError, match="low bits"):
        encode_skin(bones, None, compact, 8, counts, np.array([4, 0]))
