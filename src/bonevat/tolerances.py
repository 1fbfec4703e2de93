"""Every tolerance bonevat uses, named after what it bounds, with its derivation.

Relative figures are fractions of a mesh's bounding-box diagonal in the bind pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Spacing of float16 values in [1, 2): 2**-10. A value v rounds to within 2**-11 * 2**floor(log2 v).
HALF_EPS = float(np.finfo(np.float16).eps)
#: Spacing of float32 values in [1, 2).
FLOAT_EPS = float(np.finfo(np.float32).eps)
#: One step of an 8-bit UNORM channel.
UNORM8_STEP = 1.0 / 255.0
#: Largest integer every value up to which a float16 represents exactly.
HALF_EXACT_INT = 2048
#: A 3×3 linear part (of an inverse bind matrix, or a rest transform the bake inverts) whose
#: determinant is below this fraction of its largest entry cubed is singular for the bake: its
#: inverse would keep at most 4 of float64's 16 digits, and the GPU computes in float32 (7).
SINGULAR_TOLERANCE = 1e-12


@dataclass(frozen=True)
class Tolerances:
    """Thresholds the bake decides and warns by.

    weight_sum : a vertex's weights summing further than this from 1 are reported as unnormalised.
        glTF asks exporters to normalise within "the precision of the component type"; an 8-bit
        normalised accessor has a step of 1/255, so half a step covers honest rounding.
    texture_drift_rel, texture_drift_p99_rel : the largest vertex movement, and its 99th
        percentile over a mesh's vertices, relative to the mesh's diagonal, that texture precision
        alone may cause before ``--precision auto`` chooses float32. Each is half of the whole-chain
        budget that ``bonevat verify`` holds a bake to (max 2e-3, p99 5e-4 of the diagonal at the
        sampled frames); the other half is left to weight quantisation and frame interpolation.
    transform_fit : a delta whose linear part differs from s·R by more than this (max abs element,
        relative to s) is reported as holding scale or shear that translation+quaternion cannot hold.
        Float32 rounding of a composed hierarchy sits near 1e-6; 1e-4 is two decades above that.
    interpolation_rel, interpolation_p99_rel : the largest vertex movement, and its 99th percentile
        over a mesh's vertices, relative to the mesh's diagonal, that blending two frames may cause
        halfway between them before the default frame grid of a clip gets more frames
        (:mod:`bonevat.stages.grids`). The other half of verify's budget: at a midpoint the error
        is at most the error of the frames it blends (weights, precision, fit: held to their own
        halves) plus the blend's, so the midpoints stay within the budget the frames meet.
    loop_gap_rel : a clip whose last pose moves no vertex further than this (relative to the
        character's diagonal) from its first pose is closed: it loops with no extra interval. A
        tenth of texture_drift_rel, so a closed clip's seam is below what the texture can show.
    rebind_distance_rel, rebind_angle_deg : a source whose joint origins sit further than this from
        the skeleton's (relative to its diagonal), or turn by more, is bound at another bind pose.
        Float32 inverse bind matrices carry about 1e-7 relative error; these are two decades above.
    bind_match : joints shared by several skins must agree on their inverse bind matrices to this
        (max abs element), about 100 float32 ulps at unit scale.
    """

    weight_sum: float = 0.5 * UNORM8_STEP
    texture_drift_rel: float = 1.0e-3
    texture_drift_p99_rel: float = 2.5e-4
    transform_fit: float = 1.0e-4
    interpolation_rel: float = 1.0e-3
    interpolation_p99_rel: float = 2.5e-4
    loop_gap_rel: float = 1.0e-4
    rebind_distance_rel: float = 1.0e-5
    rebind_angle_deg: float = 1.0e-3
    bind_match: float = 1.0e-5


DEFAULT = Tolerances()
