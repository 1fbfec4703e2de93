"""The rate search's compiled midpoint differences (bonevat.kernels.midpoints) against the numpy path
that specifies them (bonevat.stages.grids._interval_diffs with the kernel off).

Both evaluate the same float64 operations in the same order per value (a blend a + (b − a) · 0.5,
:func:`bonevat.decode.spec.affine_components`' rotation, scaling and translation column, one
subtraction), with no product summed by BLAS and no multiply-add fused, so they are equal bit for
bit: every comparison here is exact.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bonevat.baked import BakeOptions
from bonevat.encode.bones import ENCODERS
from bonevat.kernels.midpoints import interval_diffs
from bonevat.sample import frame_grid
from bonevat.stages import grids
from bonevat.stages.inputs import read_inputs

ASSET = Path(__file__).resolve().parent / "assets" / "CesiumMan.glb"


def _numpy_diffs(mode, texels, pivots, keep, kept_only):
    a, b, mid = slice(0, -1, 2), slice(2, None, 2), slice(1, None, 2)
    if kept_only:
        blended = grids.mode_affines(mode, grids.blend(mode, texels[a][keep], texels[b][keep], 0.5), pivots)
        return blended - grids.mode_affines(mode, texels[mid][keep], pivots)
    diff = grids.mode_affines(mode, grids.blend(mode, texels[a], texels[b], 0.5), pivots)
    diff -= grids.mode_affines(mode, texels[mid], pivots)
    diff[~keep] = 0.0
    return diff


@pytest.mark.parametrize("mode", ["lbs", "matrix"])
def test_the_kernel_forms_the_numpy_differences_of_a_real_rig(monkeypatch, mode):
    """CesiumMan's clip at 37 fps through the rate search's own function, the kernel on and off,
    every interval kept and some left out, kept intervals only and every interval."""
    monkeypatch.setenv("BONEVAT_KERNELS", "1")
    inputs = read_inputs([ASSET], BakeOptions())
    ch, clip = inputs.character, inputs.clips[0]
    times = grids.midpoint_times(frame_grid(clip, 37.0))
    rng = np.random.default_rng(7)
    for keep in (np.ones(len(times) // 2, bool), rng.random(len(times) // 2) > 0.3):
        for kept_only in (True, False):
            found = []
            for compiled in (True, False):
                monkeypatch.setattr(grids, "COMPILED_DIFFS", compiled)
                grids.forget_diffs()
                found.append(grids._interval_diffs(mode, ch, clip, times, keep, kept_only))
            assert found[0].shape == found[1].shape and found[0].dtype == np.float64
            assert np.abs(found[1]).max() > 0
            assert np.array_equal(found[0], found[1])
    grids.forget_diffs()


def test_the_kernel_decodes_unnormalised_quaternions_and_scales_as_numpy_does():
    """Texels far from a bake's (quaternions of any length, scales from 0.1 to 10, a root-motion
    slot past the pivots that the decode drops): the same bits."""
    rng = np.random.default_rng(3)
    pivots = rng.normal(size=(5, 3))
    for mode, kinds in (("lbs", 2), ("matrix", 3)):
        texels = rng.normal(size=(9, 6, kinds, 4))
        if mode == "lbs":
            texels[..., 0, 3] = 10.0 ** rng.uniform(-1, 1, size=(9, 6))
        keep = np.array([True, False, True, True])
        for kept_only in (True, False):
            want = _numpy_diffs(mode, texels, pivots, keep, kept_only)
            got = interval_diffs(mode, texels, pivots, keep, kept_only)
            assert got.shape == want.shape == ((3 if kept_only else 4), 5, 3, 4)
            assert np.array_equal(got, want)


def test_the_encoders_give_the_kernel_float64_texels(monkeypatch):
    """The rate search takes the kernel only for float64 texels: the linear encoders' output is."""
    monkeypatch.setenv("BONEVAT_KERNELS", "1")
    inputs = read_inputs([ASSET], BakeOptions())
    from bonevat.sample import sample_deltas

    ch, clip = inputs.character, inputs.clips[0]
    deltas = sample_deltas(ch, clip, frame_grid(clip, 30.0).times)
    for mode in ("lbs", "matrix"):
        assert ENCODERS[mode](deltas, ch.skeleton.pivots)[0].dtype == np.float64


def test_bone_bounds_are_the_numpy_norms_to_rounding():
    """α (the largest Frobenius norm of a bone's 3×3 difference) and β (the largest motion of its pivot)
    against numpy's einsum forms. Both sum the same few products in another order: a sum of n
    non-negative squares moves by at most γ_n of itself (n = 9), so its square root by γ_9 / 2; the
    pivot's motion sums 4 signed products per coordinate, within γ_4 of the sum of their magnitudes
    S_i, so its length within √3 · γ_4 · max S_i plus its own 4u. The rate search scales the bound
    by 1 + 1e-9 (grids.PROOF_SLACK), far above these."""
    from bonevat.kernels.midpoints import bone_bounds

    u = 2.0**-53
    gamma = lambda n: n * u / (1 - n * u)  # noqa: E731
    rng = np.random.default_rng(11)
    diff = rng.normal(size=(37, 6, 3, 4)) * 10.0 ** rng.uniform(-6, 0, size=(37, 6, 1, 1))
    pivots = rng.normal(size=(6, 3))
    alpha, beta = bone_bounds(diff, pivots)
    want_a = np.sqrt(np.einsum("fbij,fbij->fb", diff[..., :3], diff[..., :3])).max(axis=0)
    at = np.einsum("fbij,bj->fbi", diff[..., :3], pivots) + diff[..., 3]
    want_b = np.sqrt(np.einsum("fbi,fbi->fb", at, at)).max(axis=0)
    assert np.all(np.abs(alpha - want_a) <= 2 * gamma(9) * want_a)
    s = (np.abs(diff[..., :3]) * np.abs(pivots)[None, :, None, :]).sum(-1) + np.abs(diff[..., 3])
    bound_b = np.sqrt(3) * 2 * gamma(4) * s.max(axis=(0, 2)) + 8 * u * want_b
    assert np.all(np.abs(beta - want_b) <= bound_b)
    # the frames-last view the rate search passes reads the same
    frames_last = np.ascontiguousarray(diff.transpose(1, 2, 3, 0)).transpose(3, 0, 1, 2)
    again = bone_bounds(frames_last, pivots)
    assert np.array_equal(again[0], alpha) and np.array_equal(again[1], beta)


def test_bounds_of_runs_are_each_run_s_bounds():
    """run_bounds (every block of a sectioned grid in one call) is bone_bounds of each run's frames,
    bit for bit (the same sums, the maxima over the same frames in the same order); a run of no
    frames bounds nothing (zeros)."""
    from bonevat.kernels.midpoints import bone_bounds, run_bounds

    rng = np.random.default_rng(12)
    diff = rng.normal(size=(41, 5, 3, 4))
    pivots = rng.normal(size=(5, 3))
    firsts = np.array([0, 3, 3, 17, 40])
    alpha, beta = run_bounds(diff, pivots, firsts)
    for g, (f0, f1) in enumerate(zip(firsts, [*firsts[1:], len(diff)], strict=True)):
        want = bone_bounds(diff[f0:f1], pivots) if f1 > f0 else (np.zeros(5), np.zeros(5))
        assert np.array_equal(alpha[g], want[0]) and np.array_equal(beta[g], want[1])


@pytest.mark.parametrize("kernels", ["0", "1"])
def test_gathered_columns_are_numpy_s(monkeypatch, kernels):
    """The interval store's gather, a run of consecutive columns at a time on the compiled path,
    puts each column where numpy's fancy indexing does (runs broken by a jump in either index,
    repeats, reversals)."""
    from bonevat.kernels.midpoints import gather_columns

    monkeypatch.setenv("BONEVAT_KERNELS", kernels)
    rng = np.random.default_rng(13)
    src = rng.normal(size=(24, 50))
    cases = [
        (np.arange(10, 30), np.arange(20)),
        (np.r_[0:5, 9:20, 20, 3:1:-1], np.arange(19)),
        (np.arange(12), np.r_[0:6, 7:13]),
        (rng.integers(0, 50, 17), rng.permutation(17)),
    ]
    for cols, where in cases:
        out, want = np.full((24, where.max() + 1), np.nan), np.full((24, where.max() + 1), np.nan)
        gather_columns(src, cols, where, out)
        want[:, where] = src[:, cols]
        assert np.array_equal(out, want, equal_nan=True)


def test_vertex_bounds_are_numpy_s_to_rounding():
    """vertex_bounds against the einsum form it replaced: both sum four non-negative terms
    w · (α · r + β) (three roundings in each term, three in the sum, in some order), so each is
    within γ_6 of the exact sum and the two within 2 γ_6 of either; the rate search's 1e-9 slack
    (grids.PROOF_SLACK) is far above."""
    from bonevat.kernels.midpoints import vertex_bounds

    u = 2.0**-53
    gamma6 = 6 * u / (1 - 6 * u)
    rng = np.random.default_rng(14)
    v, g, b = 300, 7, 11
    weights, bones = rng.random((v, 4)), rng.integers(0, b, (v, 4))
    reach, alpha, beta = rng.random((v, 4)) * 3, rng.random((g, b)), rng.random((g, b)) * 1e-3
    got = vertex_bounds(weights, bones, reach, alpha, beta)
    want = np.einsum("vk,gvk->vg", weights, alpha[:, bones] * reach + beta[:, bones])
    assert got.shape == (v, g)
    assert np.all(np.abs(got - want) <= 2 * gamma6 * want)
