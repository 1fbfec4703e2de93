"""Texture layout: pivot row, stacked clips, rows split over texture lines, column blocks, and the
addressing every decoder uses."""

from __future__ import annotations

import numpy as np
import pytest
from rigs import chain_rig

from bonevat.bake import BakeOptions, bake
from bonevat.decode import BoneTexture, ClipRows, frame_position
from bonevat.encode.layout import TEXEL_LAYOUTS
from bonevat.encode.texture import ADDRESSING, TextureLayout, TextureTooLarge, assemble, plan_texture


def test_rows_wrap_into_column_blocks():
    lay = plan_texture("lbs", bones=1, frames=20, max_size=8)
    assert (lay.rows, lay.height, lay.blocks, lay.width) == (21, 8, 3, 6)
    x, y = lay.address(np.arange(21), 0, 1)
    assert x.tolist() == [1] * 8 + [3] * 8 + [5] * 5
    assert y.tolist() == list(range(8)) * 2 + list(range(5))
    with pytest.raises(TextureTooLarge):
        plan_texture("lbs", bones=3, frames=20, max_size=8)


def test_a_row_wider_than_the_texture_splits_into_lines():
    # Soldier's 7434 vertices in vertex mode: 14868 texels a frame, two lines of 3717 vertices
    lay = plan_texture("vertex", bones=7434, frames=113, max_size=8192)
    assert (lay.rows_per_frame, lay.slots_per_row, lay.width, lay.height, lay.blocks) == (
        2,
        3717,
        7434,
        228,
        1,
    )
    # the widest skeleton in matrix mode: 6144 texels a frame fit one line of 8192, not of 4096
    assert plan_texture("matrix", bones=2048, frames=100, max_size=8192).rows_per_frame == 1
    lay = plan_texture("matrix", bones=2048, frames=100, max_size=4096)
    assert (lay.rows_per_frame, lay.slots_per_row, lay.width) == (2, 1024, 3072)
    # many frames of a wide row: more lines than max_size wrap into column blocks as before
    # 9000 frames of it: 55M texels, which fit 8192² only with rows split and lines wrapped
    lay = plan_texture("matrix", bones=2048, frames=9000, max_size=8192)
    assert lay.rows_per_frame > 1 and lay.blocks > 1 and lay.width <= 8192 and lay.height <= 8192


def _slot_capacity(mode: str, max_size: int) -> int:
    """Slots a max_size² texture holds when a slot's texels never straddle two lines."""
    return max_size * (max_size // TEXEL_LAYOUTS[mode].texels_per_bone)


@pytest.mark.parametrize("mode", ["lbs", "matrix", "vertex"])
def test_whatever_fits_in_max_size_squared_bakes_and_every_texel_has_its_own_address(mode):
    """Every (slots, frames, max_size) of a grid: planned exactly when the slots fit, inside the
    limit, each texel of each slot and row at its own address, a slot's texels side by side."""
    per_slot = TEXEL_LAYOUTS[mode].texels_per_bone
    for max_size in (4, 7, 12):
        for slots in (1, 2, 3, 5, 7, 11, 17, 30):
            for frames in (1, 2, 5, 13, 40):
                rows = frames + 1
                if rows * slots > _slot_capacity(mode, max_size):
                    with pytest.raises(TextureTooLarge):
                        plan_texture(mode, slots, frames, max_size)
                    continue
                lay = plan_texture(mode, slots, frames, max_size)
                assert lay.width <= max_size and lay.height <= max_size
                if slots * per_slot <= max_size and -(-rows // max_size) * slots * per_slot <= max_size:
                    assert lay.rows_per_frame == 1  # a row that fits one line keeps it
                r, b, k = np.meshgrid(np.arange(rows), np.arange(slots), np.arange(per_slot), indexing="ij")
                x, y = lay.address(r, b, k)
                assert x.min() >= 0 and y.min() >= 0 and x.max() < lay.width and y.max() < lay.height
                assert len(set(zip(x.ravel().tolist(), y.ravel().tolist(), strict=True))) == x.size
                np.testing.assert_array_equal(x, x[..., :1] + k)  # contiguous, in one line
                np.testing.assert_array_equal(y, y[..., :1] + 0 * k)


def test_the_split_addressing_reduces_to_the_one_row_arithmetic():
    """With one line per row (part = 0) the general statements give the bit-identical addresses of
    the one-row arithmetic that the shaders keep for that case."""
    lay = plan_texture("matrix", bones=2, frames=40, max_size=18)
    assert lay.rows_per_frame == 1 and lay.blocks == 3 and lay.addressing == "one_row"
    env = {"row": np.arange(41)[:, None, None], "bone": np.arange(2)[None, :, None], "k": np.arange(3)}
    env.update(lay.constants)
    for target, expr in ADDRESSING["split"]:
        env[target] = eval(expr, {"__builtins__": {}}, env)
    x, y = lay.address(env["row"], env["bone"], env["k"])
    np.testing.assert_array_equal(env["x"], x)
    np.testing.assert_array_equal(env["y"], np.broadcast_to(y, env["y"].shape))


def test_texels_that_do_not_fit_say_how_many_and_what_holds_them():
    with pytest.raises(TextureTooLarge) as exc:
        plan_texture("lbs", bones=2048, frames=20000, max_size=8192)
    message = str(exc.value)
    assert "81,924,096 texels" in message and "8192×8192" in message and "67,108,864" in message
    assert "--max-size 16384" in message
    plan_texture("lbs", bones=2048, frames=20000, max_size=16384)


def test_the_layout_reads_back_from_its_metadata():
    for lay in (plan_texture("vertex", 7434, 113, 8192), plan_texture("dqs", 19, 60, 8192)):
        d = lay.to_dict()
        assert TextureLayout.from_dict(lay.mode, d) == lay
        assert d["address"] == [f"{t} = {e}" for t, e in lay.statements]
    # a bake written before slots and slots_per_row existed: one line per row
    old = {"texels_per_bone": 2, "rows": 61, "height": 61, "blocks": 1, "block_width": 38}
    assert TextureLayout.from_dict("lbs", old) == TextureLayout("lbs", 19, 61, 61, 1)


@pytest.mark.parametrize(
    ("bones", "max_size", "split"), [(4, 16, False), (9, 24, True)], ids=["blocks", "split"]
)
def test_every_texel_lands_once_and_reads_back(bones, max_size, split):
    lay = plan_texture("lbs", bones=bones, frames=30, max_size=max_size)
    assert lay.blocks > 1 and (lay.rows_per_frame > 1) == split
    frames = np.random.default_rng(1).normal(size=(30, bones, 2, 4))
    pivots = np.arange(3.0 * bones).reshape(bones, 3)
    image = assemble(lay, pivots, frames)
    tex = BoneTexture(image, lay, [ClipRows(1, 30, 30.0, 29 / 30, 1.0)])
    for f in range(30):
        np.testing.assert_array_equal(tex.frame_texels(0, f), frames[f])
    np.testing.assert_array_equal(tex.pivots, pivots)
    # bones · 2 texels · 30 frame rows, plus one pivot texel per bone
    assert np.count_nonzero(np.any(image != 0, axis=-1)) == bones * 2 * 30 + bones


@pytest.mark.parametrize("mode", ["lbs", "matrix", "dqs", "vertex"])
def test_a_small_max_size_bakes_the_same_texels(tmp_path, mode):
    b, _ = chain_rig(30)
    p = tmp_path / "r.glb"
    p.write_bytes(b.glb())
    one = bake(p, BakeOptions(precision="float", mode=mode, fps=30.0))
    wrapped = bake(p, BakeOptions(precision="float", mode=mode, max_size=56, fps=30.0))
    assert one.layout.blocks == 1 and one.layout.rows_per_frame == 1
    # 60 or 90 texels a row, 32 rows: rows split over lines, lines over column blocks
    assert wrapped.layout.blocks > 1 and wrapped.layout.rows_per_frame > 1
    t1 = BoneTexture(one.image, one.layout, [])
    t2 = BoneTexture(wrapped.image, wrapped.layout, [])
    np.testing.assert_array_equal(t1.pivots, t2.pivots)
    for row in range(one.layout.rows):
        np.testing.assert_array_equal(t1.row_texels(row), t2.row_texels(row))


def test_frame_position_loops_and_clamps():
    closed = ClipRows(1, 5, 2.0, 2.0, 2.0)  # frames at 0, .5, 1, 1.5, 2 s; last repeats first
    a, b, u = frame_position(closed, np.array([0.25, 1.9, 2.25, -0.25]), loop=True)
    assert a.tolist() == [0, 3, 0, 3] and b.tolist() == [1, 4, 1, 4]
    np.testing.assert_allclose(u, [0.5, 0.8, 0.5, 0.5])
    opened = ClipRows(1, 5, 2.0, 2.0, 2.5)  # one more interval blends frame 4 into frame 0
    a, b, u = frame_position(opened, np.array([2.25]), loop=True)
    assert (a[0], b[0]) == (4, 0) and u[0] == pytest.approx(0.5)
    a, b, u = frame_position(opened, np.array([5.0, -1.0]), loop=False)
    assert a.tolist() == [4, 0] and b.tolist() == [4, 1] and u.tolist() == [0.0, 0.0]


def test_quaternion_signs_are_continuous_along_every_bone(tmp_path):
    from rigs import axis_angle

    b, nodes = chain_rig(2, clip=False)
    t = np.linspace(0, 1, 9)
    # a full turn and more: the matrix→quaternion step alone would flip hemispheres on the way
    b.animation("turn", [(nodes[1], "rotation", "LINEAR", t, axis_angle([0, 1, 0], np.linspace(0, 7, 9)))])
    p = tmp_path / "r.glb"
    p.write_bytes(b.glb())
    r = bake(p, BakeOptions(precision="float"))
    tex = BoneTexture(
        r.image, r.layout, [ClipRows(c.first_row, c.frames, c.rate, c.duration, c.period) for c in r.clips]
    )
    q = np.stack([tex.frame_texels(0, f)[:, 1] for f in range(r.clips[0].frames)])
    assert np.all(np.sum(q[1:] * q[:-1], axis=-1) > 0)
