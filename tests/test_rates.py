"""Frame rates chosen per clip by measurement (bonevat.stages.grids).

The rig of most tests here has an analytic midpoint error: joint j0 at the origin turns about z at
ω rad/s (LINEAR keys every 1/24 s, so the source slerps at constant speed), and its child j1, a
length L up, holds one vertex at its own origin. j1's delta is the rotation R(ωt) about the
origin, so lbs and matrix, which blend j1's pivot motion on the chord between two frames, miss the
arc by L·(1 − cos(ωh/2)) at the midpoint, h the frame interval; dqs blends the rotation itself and
misses nothing. A second vertex at j0's origin never moves, so the mesh's diagonal is L.
"""

from __future__ import annotations

import json
import math
import sys
from fractions import Fraction

import numpy as np
import pytest
from conftest import ROOT, asset
from rigs import axis_angle, strip_mesh, turning_rig_glb

from bonevat.accuracy import VertexSet
from bonevat.anim.transforms import quat_to_matrix
from bonevat.bake import BakeOptions, bake
from bonevat.cli import main
from bonevat.decode import SPEC_SKINNERS
from bonevat.encode.bones import ENCODERS
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.keyrate import KeyGrid
from bonevat.model import Channel, Clip
from bonevat.output import write_bake
from bonevat.stages.grids import (
    MAX_RATE,
    UNEVEN_BASE_RATE,
    key_rate,
    linear_skin_norms,
    mode_affines,
)
from bonevat.tolerances import DEFAULT, FLOAT_EPS
from bonevat.verify import report_text, verify

KEYS_PER_SECOND = 24
LENGTH = 2.0
sys.path.insert(0, str(ROOT / "bench"))


def _turning_rig(
    tmp_path, speeds: dict[str, float], seconds: float = 1.0, interpolation="LINEAR", blink: bool = False
):
    """The two-joint rig above with one clip per entry of ``speeds`` (clip name → ω, rad/s); blink:
    j1 also scales by STEP keys, jumping once, at half the clip."""
    b = GltfBuilder()
    j0 = b.node("j0", None)
    j1 = b.node("j1", j0, translation=[0, LENGTH, 0])
    pos = np.array([[0.0, 0.0, 0.0], [0.0, LENGTH, 0.0]])
    joints = np.array([[0, 0, 0, 0], [1, 0, 0, 0]])
    weights = np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    mesh = b.mesh("strip", [strip_mesh(b, joints, weights, pos)])
    b.node("strip", mesh=mesh, skin=0)
    bind = np.repeat(np.eye(4)[None], 2, 0)
    bind[1, 1, 3] = LENGTH
    b.skin([j0, j1], np.linalg.inv(bind))
    t = np.arange(round(seconds * KEYS_PER_SECOND) + 1) / KEYS_PER_SECOND
    for name, omega in speeds.items():
        channels = [(j0, "rotation", interpolation, t, axis_angle([0, 0, 1], omega * t))]
        if blink:
            half = np.array([0.0, seconds / 2, seconds])
            channels.append((j1, "scale", "STEP", half, np.array([[1.0] * 3, [0.5] * 3, [0.5] * 3])))
        b.animation(name, channels)
    path = tmp_path / "turning.glb"
    path.write_bytes(b.glb())
    return path


def _expected_multiple(omega: float) -> int:
    """The smallest m whose chord error L(1 − cos(ω / (2 · 24 m))) meets the interpolation budget:
    both vertices' errors are 0 and e, so the mesh's p99 (numpy's linear percentile) is 0.99 e."""
    cap = math.floor(MAX_RATE / KEYS_PER_SECOND)
    for m in range(1, cap + 1):
        e = 1.0 - math.cos(omega / (2 * KEYS_PER_SECOND * m))
        if e <= DEFAULT.interpolation_rel and 0.99 * e <= DEFAULT.interpolation_p99_rel:
            return m
    return cap


@pytest.mark.parametrize("omega", [0.05, 2.0, 4.0, 7.0])
def test_the_multiple_is_the_smallest_within_budget(tmp_path, omega):
    result = bake(_turning_rig(tmp_path, {"turn": omega}), BakeOptions(mode="lbs"))
    (clip,) = result.clips
    m = _expected_multiple(omega)
    assert clip.grid.how == "keys" and clip.grid.base_rate == pytest.approx(KEYS_PER_SECOND, rel=1e-6)
    assert clip.grid.multiple == m and not clip.grid.capped
    assert clip.frames == KEYS_PER_SECOND * m + 1 and clip.rate == pytest.approx(KEYS_PER_SECOND * m)
    step = omega / (KEYS_PER_SECOND * m)
    e = 1.0 - math.cos(step / 2)
    # the file's float32 quaternions put each key's angle within ~2 float32 ulps; e grows as step²
    assert clip.grid.midpoint["max"] == pytest.approx(e, rel=8 * FLOAT_EPS / step, abs=1e-12)


def test_slow_clips_stay_at_the_key_rate_and_fast_ones_get_more_frames(tmp_path):
    result = bake(_turning_rig(tmp_path, {"idle": 0.05, "run": 7.0}), BakeOptions(mode="matrix"))
    idle, run = result.clips
    assert idle.grid.multiple == 1 and idle.frames == KEYS_PER_SECOND + 1
    assert run.grid.multiple == _expected_multiple(7.0) > 1
    meta = result.clip_bytes(run)
    assert (
        meta == run.frames * result.layout.bones * result.layout.texels_per_bone * 4 * result.image.itemsize
    )


def test_dual_quaternions_follow_the_arc_and_stay_at_the_key_rate(tmp_path):
    """dqs blends j1's rotation about the origin itself: no chord, no error, no extra frames."""
    (clip,) = bake(_turning_rig(tmp_path, {"turn": 7.0}), BakeOptions(mode="dqs")).clips
    # what is left is the float32 rounding of the file's quaternions, a few ulps
    assert clip.grid.multiple == 1 and clip.grid.midpoint["max"] < 8 * FLOAT_EPS


def test_step_jumps_do_not_choose_the_rate(tmp_path):
    """STEP keys jump: the midpoint of an interval holding a jump stays half the jump off whatever
    the rate, so those intervals are left out of the rate's measure and the clip stays at its key
    rate (between its keys it holds still); verify still measures the jumps at the midpoints."""
    out = write_bake(bake(_turning_rig(tmp_path, {"snap": 7.0}, interpolation="STEP")), tmp_path / "b")
    meta = json.loads((out / "bonevat.json").read_text())
    (clip,) = meta["clips"]
    assert clip["sampling"]["multiple"] == 1 and clip["sampling"]["midpoint"]["max"] == 0.0
    assert not any(w["code"] == "frame-rate-cap" for w in meta["warnings"])
    jump = 2.0 * math.sin(7.0 / KEYS_PER_SECOND / 2)  # the chord one key's jump moves the tip by
    assert verify(out).to_dict()["midpoints"]["max_rel_error"] == pytest.approx(jump / 2, rel=1e-3)


def test_motion_too_fast_for_the_cap_is_reported(tmp_path):
    omega = 60.0  # 2.5 rad per key: the budget asks for about 55 frames per key
    result = bake(_turning_rig(tmp_path, {"spin": omega}), BakeOptions(mode="lbs"))
    (clip,) = result.clips
    cap = math.floor(MAX_RATE / KEYS_PER_SECOND)
    assert clip.grid.capped and clip.grid.multiple == cap and "capped" in clip.grid.reason
    (warning,) = [w for w in result.warnings if w.code == "frame-rate-cap"]
    assert "spin" in warning.message and warning.amount == pytest.approx(clip.grid.midpoint["max"])
    assert warning.amount == pytest.approx(1.0 - math.cos(omega / (2 * KEYS_PER_SECOND * cap)), rel=1e-4)


def test_fps_forces_one_rate(tmp_path):
    result = bake(_turning_rig(tmp_path, {"idle": 0.05, "run": 7.0}), BakeOptions(fps=30.0))
    assert [c.frames for c in result.clips] == [31, 31]
    assert all(c.grid.how == "forced" and c.grid.midpoint is None for c in result.clips)


def _clip(times_per_channel) -> Clip:
    channels = [
        Channel(0, "rotation", "LINEAR", np.asarray(t, float), np.zeros((len(t), 4)))
        for t in times_per_channel
    ]
    start = min(float(t[0]) for t in times_per_channel)
    end = max(float(t[-1]) for t in times_per_channel)
    return Clip("c", channels, start, end)


def test_key_rate_of_even_uneven_and_float32_keys():
    t24 = np.arange(49) / 24.0
    assert key_rate(_clip([t24, t24[::4]])) == pytest.approx(24.0, rel=1e-12)
    # float32 key times (what a glTF file stores): off the grid by an ulp, still on it
    assert key_rate(_clip([(t24 + 30.0).astype(np.float32).astype(float)])) == pytest.approx(24.0, rel=1e-5)
    assert key_rate(_clip([[0.0, 0.1, 0.25]])) == 20  # on a 20/s grid, one key missing
    assert key_rate(_clip([[0.0, 0.3, 0.37, 1.0]])) is None  # only a 100/s grid holds them
    assert key_rate(_clip([[0.5]])) is None and key_rate(_clip([[0.0, 1e4]])) is None


def test_uneven_keys_use_the_fallback_base_rate(tmp_path):
    b = GltfBuilder()
    j0 = b.node("j0", None)
    mesh = b.mesh("strip", [strip_mesh(b, [[0, 0, 0, 0]] * 2, [[1.0, 0, 0, 0]] * 2)])
    b.node("strip", mesh=mesh, skin=0)
    b.skin([j0], None)
    t = np.array([0.0, 0.3, 0.37, 1.0])
    b.animation("odd", [(j0, "rotation", "LINEAR", t, axis_angle([0, 0, 1], 0.01 * t))])
    path = tmp_path / "odd.glb"
    path.write_bytes(b.glb())
    (clip,) = bake(path).clips
    assert clip.grid.how == "uneven" and clip.grid.base_rate == UNEVEN_BASE_RATE and clip.grid.multiple == 1


@pytest.mark.parametrize("mode", ["lbs", "matrix", "dqs"])
def test_the_linear_measure_is_the_difference_of_two_spec_skins(mode):
    """linear_skin_norms on mode_affines differences = |skin_a − skin_b| from the decoder spec, to
    float64 rounding: lbs and matrix skins are linear in the bones' transforms; a dqs vertex of one
    influence moves by its bone's rigid motion alone (several blend their dual quaternions, which
    the measure approximates by blending the motions)."""
    rng = np.random.default_rng(3)
    bones, frames, v = 6, 5, 40
    deltas = np.repeat(np.eye(4)[None, None], frames, 0).repeat(bones, 1)
    for f in range(frames):
        for j in range(bones):
            q = rng.normal(size=4)
            q /= np.linalg.norm(q)
            scale = 1.0 if mode == "dqs" else 1.0 + 0.1 * rng.random()  # dqs holds rigid motion
            deltas[f, j, :3, :3] = quat_to_matrix(q) * scale
            deltas[f, j, :3, 3] = rng.normal(size=3)
    pivots = rng.normal(size=(bones, 3))
    tx, _ = ENCODERS[mode](deltas, pivots)
    w = rng.random((v, 4)) if mode != "dqs" else np.tile([1.0, 0.0, 0.0, 0.0], (v, 1))
    w /= w.sum(1, keepdims=True)
    vs = VertexSet(rng.normal(size=(v, 3)), rng.integers(0, bones, (v, 4)), w, np.zeros(v, int))
    a, b = tx[:-1], tx[1:]
    got = linear_skin_norms(vs, mode_affines(mode, a, pivots) - mode_affines(mode, b, pivots))
    skin = SPEC_SKINNERS[mode]
    pa, _ = skin(vs.positions, None, vs.bones, vs.weights, a, pivots)
    pb, _ = skin(vs.positions, None, vs.bones, vs.weights, b, pivots)
    want = np.linalg.norm(pa - pb, axis=-1).max(axis=0)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_rates_reach_the_metadata_and_the_summary(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["bake", str(asset("CesiumMan")), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    meta = json.loads((out / "bonevat.json").read_text())
    (clip,) = meta["clips"]
    s = clip["sampling"]
    assert meta["fps"] is None and s["how"] == "sections" and s["base_rate"] == 24.0
    assert s["base_rate_fraction"] == [24, 1] and clip["sections"]["key_rate_fraction"] == [24, 1]
    runs = clip["sections"]["runs"]
    # the rate written is the last section's, exactly; the largest section's multiple is the multiple
    assert clip["rate"] == 24.0 * runs[-1][2] and s["multiple"] == max(m for _, _, m in runs)
    assert clip["rate_fraction"] == [24 * runs[-1][2], 1]
    assert (
        s["midpoint"]["p99"] <= DEFAULT.interpolation_p99_rel
        and s["midpoint"]["max"] <= DEFAULT.interpolation_rel
    )
    assert s["bytes"] == clip["frames"] * meta["texture"]["layout"]["slots"] * 2 * 4 * (
        2 if meta["precision"] == "half" else 4
    )
    assert f"×{s['multiple']}" in text and "rate: keys at 24/s" in text and "sections" in text
    report = verify(out, midpoints=False)
    assert report.to_dict()["clips"][0]["sampling"] == s
    assert f"{clip['frames']} frames at" in report_text(report) and s["reason"] in report_text(report)


@pytest.mark.parametrize("intervals", [3, 6, 12, 96, 144])
def test_a_clamped_clip_ends_on_its_last_frame_at_any_rate(intervals):
    """Played without looping, t at or past the end shows the last frame itself: duration × rate
    can round a hair below the last frame's index (float32(2/3) s of 3, 6 or 12 intervals does in
    float64, other grids in float32), and a floor would show the frame before. (The shaders do the
    same: the parity tests play clips past their end.)"""
    from bonevat.decode import ClipRows, frame_position

    duration = float(np.float32(2.0 / 3.0))
    rows = ClipRows(1, intervals + 1, intervals / duration, duration, duration)
    for t in (duration, duration * 1.3):
        a, b, u = frame_position(rows, t, loop=False)
        assert (int(a), int(b), float(u)) == (intervals, intervals, 0.0)


def test_chosen_rates_are_lowered_to_fit_the_texture(tmp_path):
    """ω = 7 asks for ×7 (169 frames), more than a 16 × 16 texture holds: at --max-size 16 the
    multiple steps down to the largest whose frames fit (room kept for a root-motion slot), the
    clip is marked capped and the bake warns, naming --max-size."""
    path = _turning_rig(tmp_path, {"turn": 7.0})
    full = bake(path, BakeOptions(mode="lbs"))
    small = bake(path, BakeOptions(mode="lbs", max_size=20))
    (chosen,), (fitted,) = full.clips, small.clips
    assert chosen.grid.multiple == _expected_multiple(7.0) and not chosen.grid.capped
    assert fitted.grid.capped and fitted.grid.multiple < chosen.grid.multiple
    assert "to fit the texture" in fitted.grid.reason
    # the largest multiple that fits: one more would not (a root slot's room kept)
    from bonevat.combine import combine
    from bonevat.stages.texels import fits

    character = combine([path])
    options = BakeOptions(mode="lbs", max_size=20)
    assert fits(options, character, fitted.frames)
    assert not fits(options, character, KEYS_PER_SECOND * (fitted.grid.multiple + 1) + 1)
    (warning,) = [w for w in small.warnings if w.code == "frame-rate-cap"]
    assert "--max-size" in warning.message


# --- exact key rates (bonevat.keyrate) ---


def _float32(t) -> np.ndarray:
    return np.asarray(t, dtype=np.float64).astype(np.float32).astype(np.float64)


def test_key_rates_are_found_as_exact_rationals():
    """Keys on a DCC's grid, stored as float32 (half an ulp each), some with ±25 µs of jitter (under
    KEY_GRID_SLACK = 1e-3 of a 26.7 ms interval): the rate is the rational the grid was made with."""
    from heldout import key_times

    from bonevat.keyrate import grid_of_times

    assert grid_of_times(key_times()) == KeyGrid(Fraction(75, 2), 1308)  # the held-out character's keys
    assert grid_of_times(_float32(np.arange(49) / 24 + 30)) == KeyGrid(Fraction(24), 48)
    assert grid_of_times(_float32(np.arange(601) * 1001 / 30000)) == KeyGrid(Fraction(30000, 1001), 600)
    assert grid_of_times(_float32(np.arange(301) * 1001 / 24000 + 5)) == KeyGrid(Fraction(24000, 1001), 300)
    # keys on a coarser grid's points only: the period that divides every gap
    assert grid_of_times(_float32([0.0, 0.4, 0.7, 1.2])) == KeyGrid(Fraction(10), 12)
    # jitter of 5e-3 of an interval is off every grid; so are keys only a 100/s grid holds
    rng = np.random.default_rng(1)
    t = np.arange(200) / 30 + rng.uniform(-5e-3, 5e-3, 200) / 30
    assert grid_of_times(t) is None and grid_of_times(_float32([0.0, 0.3, 0.37, 1.0])) is None


def test_the_simplest_rational_between_two_rates():
    from bonevat.keyrate import preferred_rate, simplest_between

    assert simplest_between(Fraction(37499, 1000), Fraction(37501, 1000)) == Fraction(75, 2)
    assert simplest_between(Fraction(3, 10), Fraction(1, 3)) == Fraction(1, 3)
    # 29.97 and 30000/1001 both fit a short clip's rates: NTSC is the one named
    assert preferred_rate(29.9699, 29.9701) == Fraction(30000, 1001)
    assert preferred_rate(23.99, 24.01) == 24


def test_rates_and_durations_in_the_metadata_are_exact(tmp_path):
    """Keys at 37.5/s with float32 jitter: bonevat.json's rate is the rational (75/2 times the
    multiple), its float exactly that, and duration × rate a whole number of frame intervals."""
    rng = np.random.default_rng(2)
    t = np.arange(76) / 37.5
    t[1:-1] += rng.uniform(-2e-5, 2e-5, 74)
    glb = turning_rig_glb({"turn": (_float32(t), 3.0 * t)})
    (tmp_path / "r.glb").write_bytes(glb)
    out = write_bake(bake(tmp_path / "r.glb", BakeOptions(mode="lbs")), tmp_path / "b")
    (clip,) = json.loads((out / "bonevat.json").read_text())["clips"]
    num, den = clip["rate_fraction"]
    assert Fraction(num, den) % Fraction(75, 2) == 0 and clip["rate"] == num / den
    assert clip["sampling"]["base_rate_fraction"] == [75, 2] and clip["sampling"]["base_rate"] == 37.5
    assert clip["duration"] == 2.0 and (clip["frames"] - 1) == clip["duration"] * clip["rate"]


# --- frames in sections (bonevat.stages.sections) ---


def test_sections_address_frames_as_the_spec_says():
    """ClipRows with sections (K, F, m): a stored frame's time is at that frame (a + u = its index:
    frame a with u = 0, or, a float64 rounding below, the one before with u = 1, the same pose), a
    time halfway between two frames at a + 0.5, and the open clip's wrap interval is one frame of the
    last section."""
    from bonevat.decode import ClipRows, frame_position, frame_times

    sections = ((0, 0, 2), (3, 6, 5), (5, 16, 1))  # 2 per key, then 5, then 1; 7 key intervals
    key_rate, frames = 10.0, 16 + 2 + 1
    rows = ClipRows(1, frames, key_rate * 1, 0.7, 0.7 + 0.1, sections, key_rate)
    t = frame_times(rows)
    assert np.allclose(t[[0, 6, 16, 18]], [0.0, 0.3, 0.5, 0.7], rtol=0, atol=1e-15)
    a, b, u = frame_position(rows, t, loop=False)
    assert np.allclose(a + u, np.arange(frames), rtol=0, atol=1e-12)
    a, b, u = frame_position(rows, 0.5 * (t[:-1] + t[1:]), loop=True)
    assert np.array_equal(a, np.arange(frames - 1)) and np.array_equal(b, a + 1)
    assert np.allclose(u, 0.5, atol=1e-12)
    a, b, u = frame_position(rows, 0.75, loop=True)  # in the wrap interval: last frame into the first
    assert (int(a), int(b)) == (frames - 1, 0) and float(u) == pytest.approx(0.5)


def test_best_sections_are_the_fewest_frames():
    """The dynamic programme against every partition of a few blocks into at most 3 runs."""
    from itertools import combinations

    from bonevat.stages.sections import best_sections

    rng = np.random.default_rng(4)
    for _ in range(20):
        need = rng.integers(1, 9, 7)
        widths = rng.integers(1, 4, 7)
        runs = best_sections(need, widths, limit=3)

        def cost(cuts, need=need, widths=widths):
            ends = zip((0, *cuts), (*cuts, 7), strict=True)
            return sum(widths[a:b].sum() * need[a:b].max() for a, b in ends)

        best = min(cost(c) for k in range(3) for c in combinations(range(1, 7), k))
        starts = [j for j, _ in runs]
        assert len(runs) <= 3 and starts[0] == 0 and cost(starts[1:]) == best
        assert all(m == need[j:k].max() for (j, m), k in zip(runs, [*starts[1:], 7], strict=True))


@pytest.mark.parametrize("kernels", ["0", "1"])
def test_best_sections_choose_as_the_loop_over_run_counts(monkeypatch, kernels):
    """Among partitions of equal frames, the one the dynamic programme written count by count picks
    (numpy's first smallest per count of runs): the row-wise programme decides each tie the same,
    and so does the compiled one (bonevat.kernels.sections, taken where the kernels are)."""
    from bonevat.stages.sections import best_sections

    monkeypatch.setenv("BONEVAT_KERNELS", kernels)

    def by_counts(need, widths, limit):
        n = len(need)
        cum = np.concatenate([[0], np.cumsum(widths)])
        cost = np.full((limit + 1, n + 1), np.inf)
        back = np.zeros((limit + 1, n + 1), dtype=np.int64)
        cost[0, 0] = 0.0
        for i in range(1, n + 1):
            run = (cum[i] - cum[:i]) * np.maximum.accumulate(need[:i][::-1])[::-1]
            for s in range(1, limit + 1):
                total = cost[s - 1, :i] + run
                j = int(np.argmin(total))
                cost[s, i], back[s, i] = total[j], j
        s, out, i = int(np.argmin(cost[:, n])), [], n
        while i > 0:
            j = int(back[s, i])
            out.append((j, int(need[j:i].max())))
            i, s = j, s - 1
        return out[::-1]

    rng = np.random.default_rng(5)
    for trial in range(300):
        n = int(rng.integers(1, 30))
        need = rng.integers(1, int(rng.integers(2, 12)), n)  # few distinct needs: many ties
        widths = rng.integers(1, 4, n) if trial % 2 else np.ones(n, dtype=np.int64)
        limit = int(rng.integers(1, 9))
        assert best_sections(need, widths, limit) == by_counts(need, widths, limit)


def _burst(omega_slow=0.3, omega_fast=8.0, fast=(20, 24), seconds=2.0):
    """Key times at 24/s and angles: ω_slow rad/s except key intervals [fast) at ω_fast."""
    t = np.arange(round(seconds * KEYS_PER_SECOND) + 1) / KEYS_PER_SECOND
    speed = np.full(len(t) - 1, omega_slow)
    speed[fast[0] : fast[1]] = omega_fast
    return t, np.concatenate([[0.0], np.cumsum(speed / KEYS_PER_SECOND)])


def test_a_burst_of_fast_turning_gets_its_frames_in_a_section(tmp_path):
    """Four key intervals at 8 rad/s in a clip at 0.3 rad/s: the fast intervals get at least the
    frames per key the chord formula asks for (_expected_multiple), the rest far fewer than an even
    grid at that multiple would give them, and verify's midpoints (the whole chain, measured again)
    stay within its budget."""
    (tmp_path / "b.glb").write_bytes(turning_rig_glb({"burst": _burst()}))
    result = bake(tmp_path / "b.glb", BakeOptions(mode="lbs"))
    (clip,) = result.clips
    g = clip.grid
    m_fast = _expected_multiple(8.0)
    even = KEYS_PER_SECOND * 2 * m_fast + 1
    assert g.how == "sections" and g.grid.sectioned and clip.frames < even / 2
    per_key = {k: m for k, _, m in g.grid.sections}
    starts = sorted(per_key)
    at = lambda key: per_key[max(s for s in starts if s <= key)]  # noqa: E731
    assert all(at(k) >= m_fast for k in range(20, 24)) and at(0) < m_fast
    assert not any(w.code == "frame-rate-cap" for w in result.warnings)
    report = verify(write_bake(result, tmp_path / "out")).to_dict()
    assert report["midpoints"]["max_rel_error"] <= 2e-3 and report["midpoints"]["p99_rel_error"] <= 5e-4
    meta = json.loads((tmp_path / "out" / "bonevat.json").read_text())
    assert [tuple(r) for r in meta["clips"][0]["sections"]["runs"]] == list(g.grid.sections)


def test_extracting_root_motion_keeps_even_frames(tmp_path):
    """The root curve's ramp runs on even frames: a sectioned clip goes back to its even grid."""
    (tmp_path / "b.glb").write_bytes(turning_rig_glb({"burst": _burst()}))
    (clip,) = bake(tmp_path / "b.glb", BakeOptions(mode="lbs", root_motion="extract")).clips
    assert not clip.grid.grid.sectioned and clip.frames == KEYS_PER_SECOND * 2 * clip.grid.multiple + 1


def test_sections_are_lowered_to_fit_the_texture(tmp_path):
    """Under --max-size the sections lose a frame per key each, step by step, until the frames fit."""
    from bonevat.combine import combine
    from bonevat.stages.texels import fits

    (tmp_path / "b.glb").write_bytes(turning_rig_glb({"burst": _burst()}))
    full = bake(tmp_path / "b.glb", BakeOptions(mode="lbs")).clips[0]
    small = bake(tmp_path / "b.glb", BakeOptions(mode="lbs", max_size=20))
    (fitted,) = small.clips
    assert full.grid.how == "sections" and fitted.frames < full.frames and fitted.grid.capped
    assert fits(BakeOptions(mode="lbs", max_size=20), combine([tmp_path / "b.glb"]), fitted.frames)
    assert "to fit the texture" in fitted.grid.reason


def test_the_demo_creature_bakes_without_an_over_budget_warning(tmp_path):
    """`bonevat demo`'s creature: its lunge ('strike', Hermite keys on a 10/s grid) needs the most
    frames per key at its fastest; in sections it gets them there, fewer elsewhere, every clip's
    midpoints within the interpolation budget and the frames within the 240/s frame budget."""
    from bonevat.demo import creature_glb
    from bonevat.stages.grids import frame_budget

    (tmp_path / "c.glb").write_bytes(creature_glb())
    result = bake(tmp_path / "c.glb")
    assert not any(w.code == "frame-rate-cap" for w in result.warnings)
    strike = next(c for c in result.clips if c.name == "strike")
    assert strike.grid.how == "sections" and strike.grid.base_rate == 10
    for c in result.clips:
        assert c.grid.midpoint["max"] <= DEFAULT.interpolation_rel
        assert c.grid.midpoint["p99"] <= DEFAULT.interpolation_p99_rel
    clips = list(result.character.scene.clips)
    bases = [c.grid.base_rate for c in result.clips]
    assert sum(c.frames for c in result.clips) <= frame_budget(clips, bases)


def test_a_step_jump_is_held_by_a_frame_pair_on_its_key():
    """A STEP key on the key grid, a hair after its grid time (within the grid's tolerance, as a
    float32 key time may be): the frame before it is sampled below both times (the pose before the
    jump), the next at the later (the pose after), both addressed at the key; a section starts
    there, one frame after the run before ends, and nothing blends across the pair. A jump on the
    last key gets its pair too. The run the jump falls in keeps its frames per key either side."""
    from bonevat.anim.curves import evaluate
    from bonevat.decode import ClipRows, frame_position, frame_times
    from bonevat.sample import sectioned_grid

    times = np.array([0.0, 0.5 + 2e-5, 1.0, 1.5])  # 2 keys/s; the jump at 0.5 s is 2e-5 s late
    values = np.array([[1.0] * 3, [2.0] * 3, [2.0] * 3, [3.0] * 3])
    step = Channel(0, "scale", "STEP", times, values)
    turn = Channel(
        0, "rotation", "LINEAR", np.array([0.0, 1.5]), np.array([[0, 0, 0, 1.0], [0, 0, 0.5, 0.75**0.5]])
    )
    clip = Clip("c", [step, turn], 0.0, 1.5)
    grid = sectioned_grid(clip, Fraction(2), 3, [(0, 4)])
    # 12 frame intervals and one frame more at each jump (0.5 s and the last key; 1.0 s holds still)
    assert grid.count == 3 * 4 + 1 + 2 and grid.held == (4, 13)
    assert grid.sections == ((0, 0, 4), (1, 5, 4), (3, 14, 4))
    for i in grid.held:
        before, at = evaluate(step, grid.times[i : i + 2])
        assert grid.times[i] < grid.times[i + 1] and before.tolist() != at.tolist()
    assert evaluate(step, grid.times[4:6]).tolist() == [[1.0] * 3, [2.0] * 3]
    assert grid.times[5] == times[1] and grid.times[4] < 0.5
    rows = ClipRows(1, grid.count, 8.0, 1.5, 1.5 + 0.125, grid.sections, 2.0)
    t = frame_times(rows)
    assert t[4] == t[5] == 0.5 and t[13] == t[14] == 1.5
    # no time blends a held pair: just before a jump the frames before it, at it the pose after it
    a, b, u = frame_position(rows, np.linspace(0, 1.5, 1201), loop=False)
    for i in grid.held:
        assert not np.any((a == i) & (b == i + 1) & (u > 0))
    a, b, u = frame_position(rows, np.array([np.nextafter(0.5, 0), 0.5]), loop=False)
    assert a.tolist() == [3, 5] and u[0] == pytest.approx(1.0) and u[1] == 0.0


def test_the_demo_creature_s_step_jumps_are_held_and_every_clip_verifies_within_budget(tmp_path):
    """The demo creature's STEP keys (sway's blinking eyes, nod snapping its head between poses): a
    frame pair holds each jump (sway: its blinks at 0.9 and 1.05 s on its 40/s grid; nod: every key),
    so verify, halfway between every two frames that time plays between, finds each clip within its
    budget (max 2e-3, p99 5e-4 of each mesh's diagonal): no blend crosses a blink or a snap. Without
    the pairs, sway's midpoints across the blinks were half a blink off, 0.1 of the eye's diagonal,
    and over p99 where the blink intervals reach 1% of the midpoints."""
    from bonevat.demo import creature_glb

    (tmp_path / "c.glb").write_bytes(creature_glb())
    result = bake(tmp_path / "c.glb")
    held = {c.name: c.grid.grid.held for c in result.clips}
    assert len(held["sway"]) == 2 and len(held["nod"]) == 3 and held["strike"] == ()
    report = verify(write_bake(result, tmp_path / "out")).to_dict()
    for c in report["clips"]:
        assert c["midpoints"]["max_rel_error"] <= 2e-3, c["name"]
        assert c["midpoints"]["p99_rel_error"] <= 5e-4, c["name"]


def test_a_clip_with_a_held_step_jump_is_lowered_to_the_frame_budget(tmp_path):
    """A clip turning too fast for the 240/s frame budget, with one STEP jump held by a frame pair
    (even frames otherwise): the budget lowers its multiple as it lowers an even clip's, the jump
    stays held, and the frames fit the budget."""
    from bonevat.stages.grids import frame_budget

    path = _turning_rig(tmp_path, {"spin": 60.0}, blink=True)
    result = bake(path, BakeOptions(mode="lbs"))
    (clip,) = result.clips
    assert clip.grid.capped and len(clip.grid.grid.held) == 1
    assert len({m for _, _, m in clip.grid.grid.sections}) == 1
    clips = list(result.character.scene.clips)
    assert clip.frames <= frame_budget(clips, [clip.grid.base_rate])


def _search_inputs(path, mode: str = "lbs"):
    """What the rate search reads of ``path``: options, character, clips, every vertex with its rig
    weights, (diagonals, offsets) and mesh names."""
    from bonevat.accuracy import diagonals, mesh_offsets
    from bonevat.sample import rest_deltas
    from bonevat.stages.inputs import read_inputs
    from bonevat.stages.skins import rig_influences

    options = BakeOptions(mode=mode)
    inputs = read_inputs([path], options)
    ch = inputs.character
    probe = rig_influences(ch)
    sizes = (diagonals(probe, rest_deltas(ch), len(ch.meshes)), mesh_offsets(probe, len(ch.meshes)))
    return options, ch, inputs.clips, probe, sizes, [m.name for m in ch.meshes]


LIMITS = (DEFAULT.interpolation_rel, DEFAULT.interpolation_p99_rel)


def test_predicted_sections_are_measured_and_the_even_grid_is_searched_when_asked(tmp_path):
    """The burst clip goes in sections predicted from its key grid: the midpoint figures it reports
    are the chosen grid's as a measure of it finds them again, within budget. Its even grid, searched
    only when a bake asks for it (one that extracts root motion after sampling), is the smallest even
    multiple within budget (×(m − 1) measures over; m the chord formula's for the fast turn), and
    the sections hold fewer frames than it."""
    from bonevat.stages import grids

    (tmp_path / "b.glb").write_bytes(turning_rig_glb({"burst": _burst()}))
    options, ch, clips, probe, sizes, names = _search_inputs(tmp_path / "b.glb")
    (g,) = grids.measured_grids(options, ch, clips, probe)
    assert g.how == "sections" and g.grid.sectioned and callable(g.even)
    again = grids._worst(grids.midpoint_error("lbs", ch, clips[0], g.grid, probe, sizes, names), LIMITS)
    assert again[1] == g.midpoint and again[0] <= 1.0
    even = g.uniform
    assert g.uniform is even and not even.grid.sectioned and not even.capped
    m = even.multiple
    assert m == _expected_multiple(8.0) > 1
    below = grids.midpoint_error("lbs", ch, clips[0], float(even.base_rate * (m - 1)), probe, sizes, names)
    assert grids._worst(below, LIMITS)[0] > 1.0
    assert g.grid.count < even.grid.count


def test_block_errors_predict_other_frames_by_the_square_law(tmp_path):
    """Block errors measured on a grid predict the whole grid's share of the budget: at the grid's
    own frames (factors 1) exactly the share the whole grid measures (each vertex's worst over the
    blocks is its worst over the grid). At twice the frames per key the square law predicts a
    quarter of the error; the chord's own law, 2 sin²(ωh/4) of the diagonal at frame interval h,
    gives 1 / (4 cos²(ωh/8)): the measure at twice the frames is the prediction over cos²(ωh/8),
    within the float32 key angles' few ulps (as test_the_multiple_is_the_smallest_within_budget)."""
    from bonevat.keyrate import key_grid
    from bonevat.sample import sectioned_grid
    from bonevat.stages import grids
    from bonevat.stages.sections import block_starts

    omega, m = 4.0, 2
    _options, ch, clips, probe, sizes, names = _search_inputs(_turning_rig(tmp_path, {"turn": omega}))
    (clip,) = clips
    kg = key_grid(clip)
    starts = block_starts(kg.intervals)
    at_m = sectioned_grid(clip, kg.rate, kg.intervals, [(0, m)])
    errors = grids.block_errors("lbs", ch, clip, at_m, starts, probe, sizes, LIMITS, True)
    whole = grids._worst(grids.midpoint_error("lbs", ch, clip, at_m, probe, sizes, names), LIMITS)[0]
    assert errors.scaled(np.ones(len(starts)))[0] == whole
    twice = sectioned_grid(clip, kg.rate, kg.intervals, [(0, 2 * m)])
    measured = grids._worst(grids.midpoint_error("lbs", ch, clip, twice, probe, sizes, names), LIMITS)[0]
    h = 1.0 / (KEYS_PER_SECOND * m)
    predicted = errors.scaled(np.full(len(starts), 0.25))[0] / math.cos(omega * h / 8) ** 2
    assert measured == pytest.approx(predicted, rel=8 * FLOAT_EPS / (omega * h))


def test_the_blocks_of_the_fast_turn_decide_and_get_the_frames_the_prediction_asks(tmp_path):
    """The burst's errors at one frame per key: the blocks that decide the whole grid's excess are
    among the fast turn's (key intervals 20 to 23: the still vertex, also read by the p99 of two,
    decides nothing); the sections predicted from them give those
    blocks the fewest frames per key the square law predicts within budget, ⌈√share⌉ (the rig's
    one moving vertex is each block's max and p99), and the prediction of the sections is within."""
    from bonevat.keyrate import key_grid
    from bonevat.sample import MAX_SECTIONS, sectioned_grid
    from bonevat.stages import grids
    from bonevat.stages.sections import _per_block, _predicted_runs, block_starts

    (tmp_path / "b.glb").write_bytes(turning_rig_glb({"burst": _burst()}))
    _options, ch, clips, probe, sizes, _names = _search_inputs(tmp_path / "b.glb")
    (clip,) = clips
    kg = key_grid(clip)
    starts = block_starts(kg.intervals)
    keys = sectioned_grid(clip, kg.rate, kg.intervals, [(0, 1)])
    errors = grids.block_errors("lbs", ch, clip, keys, starts, probe, sizes, LIMITS, True)
    ones = np.ones(len(starts), dtype=np.int64)
    ratio, deciding = errors.scaled(ones.astype(float))
    assert ratio > 1.0 and deciding.any() and set(np.flatnonzero(deciding)) <= {20, 21, 22, 23}
    widths = np.diff(np.concatenate([starts, [kg.intervals]]))
    runs = _predicted_runs(errors, ones, ones, widths, MAX_SECTIONS, 40)
    per = _per_block(runs, len(starts))
    assert (per[20:24] == math.ceil(math.sqrt(errors.share[20:24].max()))).all()
    assert errors.scaled(1.0 / per**2)[0] <= 1.0 and per[0] < per[20]


def test_the_prediction_s_p99_is_numpy_s():
    """grids.percentile99, the prediction's p99 of a mesh's vertices by one partition, is
    np.percentile(·, 99) bit for bit (the same operations: numpy 1.26's linear method), on arrays of
    every size from one value, with ties and zeros as still vertices give, and NaN."""
    from bonevat.stages.grids import percentile99

    rng = np.random.default_rng(7)
    for trial in range(2000):
        n = int(rng.integers(1, 400))
        x = rng.random(n) * 10.0 ** rng.uniform(-8, 2)
        if trial % 3 == 0:
            x[rng.random(n) < 0.5] = 0.0
        if trial % 7 == 0:
            x = np.round(x, 1)
        if trial % 97 == 0:
            x[0] = np.nan
        assert np.array_equal(percentile99(x), np.percentile(x, 99), equal_nan=True)
