"""Texture layout: pivot row, stacked clips, column blocks, and the addressing every decoder uses."""

from __future__ import annotations

import numpy as np
import pytest
from rigs import chain_rig

from bonevat.bake import BakeOptions, bake
from bonevat.decode import BoneTexture, ClipRows, frame_position
from bonevat.encode.texture import TextureTooLarge, assemble, plan_texture


def test_rows_wrap_into_column_blocks():
    lay = plan_texture("lbs", bones=1, frames=20, max_size=8)
    assert (lay.rows, lay.height, lay.blocks, lay.width) == (21, 8, 3, 6)
    x, y = lay.address(np.arange(21), 0, 1)
    assert x.tolist() == [1] * 8 + [3] * 8 + [5] * 5
    assert y.tolist() == list(range(8)) * 2 + list(range(5))
    with pytest.raises(TextureTooLarge):
        plan_texture("lbs", bones=3, frames=20, max_size=8)


def test_every_texel_lands_once_and_reads_back():
    lay = plan_texture("lbs", bones=4, frames=30, max_size=16)
    assert lay.blocks == 2
    frames = np.random.default_rng(1).normal(size=(30, 4, 2, 4))
    pivots = np.arange(12.0).reshape(4, 3)
    image = assemble(lay, pivots, frames)
    tex = BoneTexture(image, lay, [ClipRows(1, 30, 30.0, 29 / 30, 1.0)])
    for f in range(30):
        np.testing.assert_array_equal(tex.frame_texels(0, f), frames[f])
    np.testing.assert_array_equal(tex.pivots, pivots)
    # 4 bones · 2 texels · 30 frame rows, plus one pivot texel per bone
    assert np.count_nonzero(np.any(image != 0, axis=-1)) == 4 * 2 * 30 + 4


def test_a_small_max_size_bakes_the_same_texels(tmp_path):
    b, _ = chain_rig(4)
    p = tmp_path / "r.glb"
    p.write_bytes(b.glb())
    one = bake(p, BakeOptions(precision="float"))
    wrapped = bake(p, BakeOptions(precision="float", max_size=16))
    assert one.layout.blocks == 1 and wrapped.layout.blocks == 2
    t1 = BoneTexture(one.image, one.layout, [])
    t2 = BoneTexture(wrapped.image, wrapped.layout, [])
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
