"""The decoder: what every shader computes, from a bake's files alone.

:mod:`bonevat.decode.spec` is the executable specification (influences, frame addressing, the
skinners of every mode, :func:`evaluate` and its features). Each faster implementation is a module
of its own, a mapping from mode to skinner with the specification's signature, tested against it:

- :mod:`bonevat.decode.gathers` (``"gathers"``): numpy, the same numbers bit for bit;
- :mod:`bonevat.decode.linear` (``"linear"``): BLAS products of per-bone matrices, within float
  rounding;
- :mod:`bonevat.decode.compiled` (``"compiled"``): numba kernels, within float rounding.

Callers choose one by name (:func:`skinners`) or pass the mapping itself; :data:`SKINNERS` is the
one that ``evaluate``, verify and the bake's accuracy pass use unless told otherwise. No module
changes another's mapping.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from types import MappingProxyType

from bonevat.decode import spec
from bonevat.decode.compiled import COMPILED_SKINNERS
from bonevat.decode.gathers import (
    FAST_SKINNERS,
    skin_dqs_fast,
    skin_lbs_fast,
    skin_matrix_fast,
)
from bonevat.decode.linear import (
    LINEAR_DENSITY_LIMIT,
    LINEAR_SKINNERS,
    DqsBlocks,
    _affine_table,
    blend_components,
    dqs_blocks,
    skin_dqs_linear,
    skin_lbs_linear,
    skin_matrices_linear,
    skin_matrix_linear,
    vertex_blocks,
    weight_rows,
)
from bonevat.decode.spec import (
    INFLUENCE_LODS,
    SPEC_SKINNERS,
    W0_LOW_STEP,
    BoneTexture,
    ClipRows,
    JointSkeleton,
    affine_components,
    affine_inverse,
    affine_product,
    blend,
    blend_locals,
    blend_poses,
    bone_affines,
    frame_position,
    frame_times,
    influences_of,
    joint_blend_texels,
    joint_pose_blend,
    joint_skeleton,
    joint_texels,
    keep_influences,
    pose_affines,
    pose_blend,
    quat_from_rotation,
    quat_product,
    quat_rotate,
    quat_slerp,
    require_same_skeleton,
    root_apply,
    root_compose,
    root_loops,
    root_motion,
    root_ramp_phase,
    rotation_components,
    skeleton_table,
    skin_dqs,
    skin_lbs,
    skin_matrices,
    skin_matrix,
    skin_vertex,
    split_rotation,
    unpack_influences,
)

#: The implementations by name: each maps a mode to a skinner with :func:`skin_lbs`' signature.
IMPLEMENTATIONS: Mapping[str, Mapping] = MappingProxyType(
    {
        "spec": SPEC_SKINNERS,
        "gathers": FAST_SKINNERS,
        "linear": LINEAR_SKINNERS,
        "compiled": COMPILED_SKINNERS,
    }
)
#: The implementation used where a caller names none.
DEFAULT_IMPLEMENTATION = "compiled"


def skinners(name: str = DEFAULT_IMPLEMENTATION) -> Mapping:
    """The skinners of the implementation ``name`` (a key of :data:`IMPLEMENTATIONS`)."""
    try:
        return IMPLEMENTATIONS[name]
    except KeyError:
        raise ValueError(
            f"unknown decoder implementation {name!r}: use one of {sorted(IMPLEMENTATIONS)}"
        ) from None


#: What evaluate, verify and the bake's accuracy pass call: the default implementation's skinners.
SKINNERS: Mapping = skinners()


def _with_default(fn):
    """``fn`` of :mod:`bonevat.decode.spec` with ``skinners`` defaulting to :data:`SKINNERS`."""

    @functools.wraps(fn)
    def call(*args, skinners: Mapping | None = None, **kwargs):
        return fn(*args, skinners=SKINNERS if skinners is None else skinners, **kwargs)

    return call


evaluate = _with_default(spec.evaluate)
evaluate_blend = _with_default(spec.evaluate_blend)
evaluate_root_motion = _with_default(spec.evaluate_root_motion)
evaluate_motion = _with_default(spec.evaluate_motion)

__all__ = [
    "COMPILED_SKINNERS",
    "DEFAULT_IMPLEMENTATION",
    "FAST_SKINNERS",
    "IMPLEMENTATIONS",
    "INFLUENCE_LODS",
    "LINEAR_DENSITY_LIMIT",
    "LINEAR_SKINNERS",
    "SKINNERS",
    "SPEC_SKINNERS",
    "W0_LOW_STEP",
    "BoneTexture",
    "ClipRows",
    "DqsBlocks",
    "JointSkeleton",
    "_affine_table",
    "affine_components",
    "affine_inverse",
    "affine_product",
    "blend",
    "blend_components",
    "blend_locals",
    "blend_poses",
    "bone_affines",
    "bone_delta",
    "bone_transform",
    "dqs_blocks",
    "evaluate",
    "evaluate_blend",
    "evaluate_motion",
    "evaluate_root_motion",
    "frame_position",
    "frame_times",
    "influences_of",
    "joint_blend_texels",
    "joint_pose_blend",
    "joint_skeleton",
    "joint_texels",
    "keep_influences",
    "pose_affines",
    "pose_blend",
    "quat_from_rotation",
    "quat_product",
    "quat_rotate",
    "quat_slerp",
    "require_same_skeleton",
    "root_apply",
    "root_compose",
    "root_loops",
    "root_motion",
    "root_ramp_phase",
    "rotation_components",
    "skeleton_table",
    "skin_dqs",
    "skin_dqs_fast",
    "skin_dqs_linear",
    "skin_lbs",
    "skin_lbs_fast",
    "skin_lbs_linear",
    "skin_matrices",
    "skin_matrices_linear",
    "skin_matrix",
    "skin_matrix_fast",
    "skin_matrix_linear",
    "skin_vertex",
    "skinners",
    "split_rotation",
    "unpack_influences",
    "vertex_blocks",
    "weight_rows",
]

# sockets: a bone's own animated transform, for props (bonevat.sockets imports the decoder lazily)
from bonevat.sockets import bone_delta, bone_transform  # noqa: E402
