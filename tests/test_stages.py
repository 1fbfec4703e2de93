"""The bake's stages (bonevat.stages), each on its own, and composed by hand as bake() composes them."""

from __future__ import annotations

import numpy as np
import pytest
from rigs import axis_angle, chain_rig

from bonevat.bake import BakeOptions, bake
from bonevat.encode.layout import FIRST_FRAME_ROW
from bonevat.errors import InputError
from bonevat.stages.grids import forced_grids
from bonevat.stages.inputs import read_inputs
from bonevat.stages.poses import extract_root_motion, sample
from bonevat.stages.precision import candidates, choose_precision
from bonevat.stages.report import bake_warnings
from bonevat.stages.result import bake_result
from bonevat.stages.skins import encode_skins
from bonevat.stages.texels import encode_texels


def _rig(tmp_path, travel: float = 0.0):
    """chain_rig's 3-joint chain with two clips; ``travel`` moves the root that far along +x."""
    b, nodes = chain_rig(3)
    t = np.array([0.0, 0.5, 1.0])
    b.animation(
        "walk",
        [
            (nodes[0], "translation", "LINEAR", t, np.stack([travel * t, 0 * t, 0 * t], 1)),
            (nodes[1], "rotation", "LINEAR", t, axis_angle([0, 0, 1], [0.0, 0.3, 0.0])),
        ],
    )
    path = tmp_path / "rig.glb"
    path.write_bytes(b.glb())
    return path


@pytest.mark.parametrize(
    "options, words",
    [
        (BakeOptions(mode="spline"), "mode 'spline'"),
        (BakeOptions(precision="double"), "unknown precision"),
        (BakeOptions(fps=0.0), "fps must be positive"),
        (BakeOptions(root_motion="sometimes"), "unknown root motion"),
        (BakeOptions(weight_bits=4), "8 or 16 bits"),
    ],
)
def test_inputs_refuse_options_before_reading(tmp_path, options, words):
    """The options are checked first: a source that does not even exist is never opened."""
    missing = tmp_path / "never-read.glb"
    with pytest.raises(InputError, match=words) as err:
        read_inputs([missing], options)
    assert "never-read.glb" in str(err.value)


def test_inputs_pick_clips_in_the_order_asked(tmp_path):
    path = _rig(tmp_path)
    assert [c.name for c in read_inputs([path], BakeOptions(clips=("walk", "bend", "walk"))).clips] == [
        "walk",
        "bend",
    ]
    with pytest.raises(InputError, match="no clip named 'run'"):
        read_inputs([path], BakeOptions(clips=("run",)))


def _stages(path, options):
    inputs = read_inputs([path], options)
    grids = forced_grids(inputs.clips, options.fps)
    sampled = sample(inputs.character, inputs.clips, grids)
    skins = encode_skins(inputs.character, inputs.influences, options.weight_bits, np.concatenate(sampled))
    poses = extract_root_motion(options, inputs.character, sampled, skins)
    texels = encode_texels(options, inputs.character, poses)
    measured = choose_precision(options, inputs.character.skeleton, skins, poses, texels, path)
    return inputs, grids, sampled, skins, poses, texels, measured


def test_stages_composed_by_hand_give_bake(tmp_path):
    path = _rig(tmp_path)
    options = BakeOptions(fps=10.0)
    inputs, grids, sampled, skins, poses, texels, measured = _stages(path, options)
    warnings = bake_warnings(inputs, grids, skins, poses, texels, measured, options)
    by_hand = bake_result(options, inputs, grids, skins, poses, texels, measured, warnings)
    direct = bake(path, options)
    assert np.array_equal(by_hand.image, direct.image) and by_hand.precision == direct.precision
    assert [(c.name, c.first_row, c.frames) for c in by_hand.clips] == [
        (c.name, c.first_row, c.frames) for c in direct.clips
    ]
    # each stage's data: one (F, B, 4, 4) pose array per clip, rows back to back after the pivot row
    assert [d.shape for d in sampled] == [(g.grid.count, 3, 4, 4) for g in grids]
    assert by_hand.clips[0].first_row == FIRST_FRAME_ROW
    assert by_hand.clips[1].first_row == FIRST_FRAME_ROW + by_hand.clips[0].frames
    assert texels.layout.bones == 3 and poses.root is None  # nothing travels: auto keeps the bones


def test_the_root_stage_takes_travel_out_and_adds_a_slot(tmp_path):
    path = _rig(tmp_path, travel=5.0)
    _, _, sampled, _, poses, texels, _ = _stages(path, BakeOptions(fps=10.0))
    assert poses.root == 0 and len(poses.curves) == 2 and texels.layout.bones == 4
    walk = poses.deltas[1]
    # the root's pivot stays where it started; the sampled poses still travel
    assert np.abs(walk[:, 0, 0, 3] - walk[0, 0, 0, 3]).max() < 1e-9
    assert sampled[1][-1, 0, 0, 3] - sampled[1][0, 0, 0, 3] == pytest.approx(5.0)


def test_precision_candidates_in_order_of_preference(tmp_path):
    huge = np.full((2, 2, 4), 1e6)
    assert candidates(BakeOptions(), np.zeros((2, 2, 4)), "x") == ["half", "float"]
    assert candidates(BakeOptions(), huge, "x") == ["float"]
    assert candidates(BakeOptions(precision="float"), huge, "x") == ["float"]
    with pytest.raises(InputError, match="beyond float16"):
        candidates(BakeOptions(precision="half"), huge, "x")
