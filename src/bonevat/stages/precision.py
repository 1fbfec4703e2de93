"""Stage 7: the texture rounded to each candidate precision, measured, and one kept.

``--precision auto`` measures float16 and float32 in one pass over the frames (the exact and fitted
skins are shared, :func:`bonevat.accuracy.clip_errors`) and keeps float16 where the drift it adds
is within tolerance for every mesh; ``half`` and ``float`` measure only themselves. The float16
candidate is the texture as written, subnormals already rounded away (:mod:`bonevat.encode.halfs`),
so what is measured is what every engine loads.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bonevat.accuracy import ClipError, clip_errors
from bonevat.baked import HALF_MAX, BakeOptions
from bonevat.encode.halfs import to_half
from bonevat.encode.layout import FIRST_FRAME_ROW, PIVOT_ROW
from bonevat.encode.texture import TextureLayout
from bonevat.errors import BakeWarning, InputError
from bonevat.jit import use_kernels
from bonevat.rootmotion import residual_drift
from bonevat.stages.poses import Poses
from bonevat.stages.skins import Skins
from bonevat.stages.texels import Texels
from bonevat.tolerances import Tolerances


@dataclass
class Measured:
    """The precision kept, its texture, each clip's errors with it, and the decision's warnings.

    drift : the largest distance the stored texels move a vertex from the fitted texels (scene
    units); fit_error : the largest the mode's texels move one from the exact deltas.
    """

    precision: str
    image: np.ndarray
    errors: list[ClipError]
    drift: float
    fit_error: float
    warnings: list[BakeWarning] = field(default_factory=list)


def candidates(options: BakeOptions, image: np.ndarray, path) -> list[str]:
    """The precisions to measure, in order of preference; InputError when ``half`` is forced on
    values beyond float16's range."""
    # |v| ≤ HALF_MAX for all v, by two reductions and no (H, W, 4) temporary (a NaN fails either way)
    overflow = not (image.size == 0 or (-image.min() <= HALF_MAX and image.max() <= HALF_MAX))
    if options.precision == "half" and overflow:
        raise InputError(
            path,
            f"bone transforms reach {np.abs(image).max():.6g}, beyond float16's {HALF_MAX:g}",
            "bake with --precision float",
        )
    if options.precision != "auto":
        return [options.precision]
    return ["float"] if overflow else ["half", "float"]


def measure_candidates(
    options: BakeOptions, sk, skins: Skins, poses: Poses, texels: Texels, path, only=None
) -> dict[str, tuple[np.ndarray, list[ClipError]]]:
    """{precision: (stored image, per-clip errors)} for every candidate (those of ``only`` when
    given), in one pass over the frames."""
    layout = texels.layout
    wanted = candidates(options, texels.image, path) if only is None else only
    images = {p: _round_to(texels.image, p) for p in wanted}
    px, py = layout.address(PIVOT_ROW, np.arange(min(sk.count, layout.bones)))
    errors: dict[str, list[ClipError]] = {p: [] for p in images}
    row = FIRST_FRAME_ROW
    for deltas, tx in zip(poses.deltas, texels.texels, strict=True):
        rows = np.arange(row, row + len(deltas))
        stored = {p: (_gather(img, layout, rows), img[py, px, :3]) for p, img in images.items()}
        found = clip_errors(skins.vertices, deltas, tx, sk.pivots, stored, skins.offsets, options.mode)
        for p, err in found.items():
            errors[p].append(err)
        row += len(deltas)
    return {p: (images[p], errors[p]) for p in images}


def choose_precision(options: BakeOptions, sk, skins: Skins, poses: Poses, texels: Texels, path) -> Measured:
    """Measure the candidates and keep the first whose drift is within tolerance (auto), or the
    forced one with a warning of how far it moves vertices. On the compiled path the next candidate
    is measured only where the first is over (there each precision's figures are its own: measured
    apart or in one pass they are the same, tests/test_bake_shortcuts.py)."""
    tol = options.tolerances
    order = candidates(options, texels.image, path)
    # the compiled pass measures each precision on its own (numpy's float32 products of all of them
    # at once round the shared figures by the products' width: one pass there, as before)
    apart = use_kernels(len(skins.vertices.positions) * max((len(d) for d in poses.deltas), default=0))
    measured = measure_candidates(options, sk, skins, poses, texels, path, order[:1] if apart else None)
    precision = order[0]
    over = drift_over(measured[precision][1], skins, tol)
    if poses.root is not None and not over:
        over = root_drift_over(measured[precision][0], texels.layout, poses, skins, tol)
    warnings = []
    if options.precision == "auto" and precision == "half" and over:
        message = f"float16 would move {over}; baked as float32"
        warnings.append(BakeWarning("precision-auto", message, 1.0, loss=False))
        precision, over = "float", ""
        if precision not in measured:
            measured.update(measure_candidates(options, sk, skins, poses, texels, path, [precision]))
    image, errors = measured[precision]
    if options.precision == "auto" and "half" not in order:
        warnings.append(
            BakeWarning(
                "precision-auto",
                "bone transforms exceed float16's range; baked as float32",
                float(np.abs(texels.image).max()),
                loss=False,
            )
        )
    drift = max((float(e.stored.max()) for e in errors), default=0.0)
    fit_err = max((float(e.fit.max()) for e in errors), default=0.0)
    if precision == "half" and over:
        warnings.append(
            BakeWarning(
                "precision-drift",
                f"float16 texels move {over} (up to {drift:.3g} scene units); --precision float removes it",
                drift,
            )
        )
    return Measured(precision, image, errors, drift, fit_err, warnings)


def drift_over(errors: list[ClipError], skins: Skins, tol: Tolerances) -> str:
    """'' when texture drift is within tolerance for every mesh, else what is over, in words.

    Per mesh: each vertex's worst drift over every clip, relative to the mesh's diagonal; its max
    and its 99th percentile must meet ``texture_drift_rel`` and ``texture_drift_p99_rel``.
    """
    worst = np.max(np.stack([e.stored for e in errors]), axis=0)
    offsets, diag = skins.offsets, skins.diagonals
    for m, name in enumerate(skins.names):
        rel = worst[offsets[m] : offsets[m + 1]] / max(diag[m], 1e-30)
        if not len(rel):
            continue
        mx, p99 = float(rel.max()), float(np.percentile(rel, 99))
        if mx > tol.texture_drift_rel or p99 > tol.texture_drift_p99_rel:
            return (
                f"vertices of '{name}' by up to {mx:.2e} of its diagonal, p99 {p99:.2e} (tolerance "
                f"{tol.texture_drift_rel:.0e}, p99 {tol.texture_drift_p99_rel:.1e})"
            )
    return ""


def root_drift_over(image, layout: TextureLayout, poses: Poses, skins: Skins, tol: Tolerances) -> str:
    """'' when the stored root curve moves vertices within ``texture_drift_rel`` of the smallest
    mesh diagonal, else what is over, in words (vertices within the rest pose's ground radius)."""
    rest_world, diag = skins.rest_world, skins.diagonals
    radius = float(np.hypot(rest_world[:, 0], rest_world[:, 2]).max(initial=0.0))
    row, worst = FIRST_FRAME_ROW, 0.0
    for curve in poses.curves:
        rows = np.arange(row, row + len(curve.residual))
        x, y = layout.address(rows, layout.bones - 1, 0)
        worst = max(worst, residual_drift(curve.residual, image[y, x, :3], radius))
        row += len(rows)
    limit = tol.texture_drift_rel * float(np.min(diag[diag > 0], initial=np.inf))
    if worst <= limit:
        return ""
    return f"the root motion curve by up to {worst:.3g} scene units (tolerance {limit:.3g})"


def _round_to(image: np.ndarray, precision: str) -> np.ndarray:
    """The texture as stored: float32, or float16 with no subnormals (:mod:`bonevat.encode.halfs`)."""
    return to_half(image) if precision == "half" else image.astype(np.float32)


def _gather(image: np.ndarray, layout: TextureLayout, rows: np.ndarray) -> np.ndarray:
    """(R, B, T, 4) texels of ``rows`` from a texture image."""
    bone = np.arange(layout.bones)
    k = np.arange(layout.texels_per_bone)
    x, y = layout.address(rows[:, None, None], bone[None, :, None], k[None, None, :])
    return image[y, x]
