"""Several sources sharing one skeleton: meshes at the same or another bind pose, animation-only
files, and the errors when they do not share it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rigs import axis_angle, strip_mesh

from bonevat.anim.transforms import compose_trs
from bonevat.cli import main
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.verify import verify


def family_member(
    bend: float = 0.0,
    names=("hip", "knee", "ankle"),
    parents=(None, 0, 1),
    clip=True,
    mesh=True,
    extra_node: str | None = None,
) -> bytes:
    """A three-joint leg bound with the knee bent by ``bend`` radians at the bind pose; one vertex
    per joint plus one halfway, weighted between neighbours; clip 'kick' swings the hip."""
    b = GltfBuilder()
    rest = [
        compose_trs(
            np.array([0.0, -0.0 if i == 0 else -0.5, 0.0]),
            axis_angle([0, 0, 1], bend if i == 1 else 0.0),
            np.ones(3),
        )
        for i in range(3)
    ]
    nodes = []
    for i, name in enumerate(names):
        parent = None if parents[i] is None else nodes[parents[i]]
        nodes.append(b.node(name, parent, matrix=rest[i].T))
    if extra_node:
        b.node(extra_node, nodes[-1], translation=[0, -0.2, 0])
    world = [rest[0]]
    for i in (1, 2):
        world.append(world[i - 1] @ rest[i])
    if mesh:
        local = np.array([[0.1, 0.0, 0.0, 1.0]])
        pos = np.concatenate(
            [(w @ local.T).T[:, :3] for w in world]
            + [
                (
                    (world[0] @ compose_trs(np.array([0, -0.25, 0]), np.array([0, 0, 0, 1.0]), np.ones(3)))
                    @ local.T
                ).T[:, :3]
            ]
        )
        joints = [[0, 0, 0, 0], [1, 0, 0, 0], [2, 0, 0, 0], [0, 1, 0, 0]]
        weights = [[1, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0], [0.5, 0.5, 0, 0]]
        m = b.mesh("leg", [strip_mesh(b, joints, weights, pos)])
        b.node("leg", mesh=m, skin=0)
        b.skin(nodes, np.linalg.inv(np.stack(world)))
    if clip:
        t = np.array([0.0, 0.5, 1.0])
        b.animation("kick", [(nodes[0], "rotation", "LINEAR", t, axis_angle([1, 0, 0], [0.0, 0.8, 0.0]))])
    return b.glb()


def anim_only(extra: bool = True) -> bytes:
    b = GltfBuilder()
    hip = b.node("hip")
    knee = b.node("knee", hip, translation=[0, -0.5, 0])
    b.node("ankle", knee, translation=[0, -0.5, 0])
    tail = b.node("tail", hip) if extra else None
    t = np.array([0.0, 1.0, 2.0])
    channels = [(knee, "rotation", "LINEAR", t, axis_angle([0, 0, 1], [0.0, 0.9, 0.0]))]
    if tail is not None:
        channels.append((tail, "translation", "LINEAR", t, np.zeros((3, 3))))
    b.animation("bendknee", channels)
    return b.glb()


def write(tmp_path, name, data):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_meshes_and_animation_files_bake_into_one_texture(tmp_path, capsys):
    body = write(tmp_path, "body.glb", family_member())
    outfit = write(tmp_path, "outfit.glb", family_member(clip=False))
    clips = write(tmp_path, "clips.glb", anim_only())
    out = tmp_path / "crowd"
    assert main(["bake", str(body), str(outfit), str(clips), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "tail" in err  # the animation file's unknown joint is reported
    meta = json.loads((out / "bonevat.json").read_text())
    assert [c["name"] for c in meta["clips"]] == ["kick", "bendknee"]
    assert [m["name"] for m in meta["meshes"]["items"]] == ["body/leg", "outfit/leg"]
    assert [s["file"] for s in meta["sources"]] == ["body.glb", "outfit.glb", "clips.glb"]
    report = verify(out)
    assert report.passed, report.to_dict()


def test_another_bind_pose_needs_rebind_and_then_verifies(tmp_path, capsys):
    body = write(tmp_path, "body.glb", family_member())
    bent = write(tmp_path, "bent.glb", family_member(bend=0.6, clip=False))
    out = tmp_path / "crowd"
    assert main(["bake", str(body), str(bent), "-o", str(out)]) == 2
    line = capsys.readouterr().err.strip()
    assert "bent.glb" in line and "another bind pose" in line and "knee" in line and "--rebind" in line
    assert not out.exists()
    clips = write(tmp_path, "clips.glb", anim_only(extra=False))
    assert main(["bake", str(body), str(bent), str(clips), "-o", str(out), "--rebind"]) == 0
    meta = json.loads((out / "bonevat.json").read_text())
    # the two joints bound differently get variant bones; the hip, bound alike, is shared
    assert [b["name"] for b in meta["bones"]] == ["hip", "knee", "ankle", "knee@bent", "ankle@bent"]
    assert [b["parent"] for b in meta["bones"]][3:] == [0, 1]
    report = verify(out)
    bent_mesh = [m for c in report.clips for m in c.meshes if m.name == "bent/leg"]
    # the rebound mesh, against its own rig (its bind pose), meets the budget every other mesh meets,
    # also in the clip that bends the very joint bound differently
    assert [c.name for c in report.clips] == ["kick", "bendknee"]
    assert all(m.frames.max_rel_error <= report.tolerance for m in bent_mesh)
    assert report.passed, report.to_dict()


@pytest.mark.parametrize(
    "member, problem",
    [
        (lambda: family_member(names=("hip", "knee", "toe")), "joints the skeleton lacks: toe"),
        (lambda: family_member(parents=(None, 0, 0)), "joint 'ankle' has parent 'hip'"),
    ],
)
def test_sources_that_do_not_share_the_skeleton_are_refused(tmp_path, capsys, member, problem):
    body = write(tmp_path, "body.glb", family_member())
    other = write(tmp_path, "other.glb", member())
    assert main(["bake", str(body), str(other), "-o", str(tmp_path / "out")]) == 2
    line = capsys.readouterr().err.strip()
    assert "other.glb" in line and problem in line
