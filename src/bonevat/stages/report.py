"""Stage 8: the warnings of what the bake could not hold, each with how much was lost.

The stages before collect their own (reading, engine profiles, the precision decision); these are
the rest: the mode's fit, the influences dropped, vertex attributes not carried, a root motion too
far for float32.
"""

from __future__ import annotations

import numpy as np

from bonevat.encode.layout import TEXEL_LAYOUTS
from bonevat.encode.skin import influence_warnings
from bonevat.errors import BakeWarning
from bonevat.rig import Character
from bonevat.tolerances import Tolerances


def bake_warnings(inputs, grids, skins, poses, texels, measured, options) -> list[BakeWarning]:
    """Every warning of the bake, in the order the stages raised them."""
    tol = options.tolerances
    sk = inputs.character.skeleton
    out = list(inputs.warnings)
    out += rate_cap_warnings(inputs.clips, grids)
    if poses.root is not None:
        out += root_range_warnings(poses.curves, inputs.clips, skins.rest_world, skins.diagonals, tol)
    out += measured.warnings
    out += fit_warnings(texels.fits, measured.errors, sk.names, tol, skins.scene_diagonal, options.mode)
    out += influence_warnings(skins.stats, tol)
    out += attribute_warnings(inputs.character)
    return out


def rate_cap_warnings(clips, grids) -> list[BakeWarning]:
    """Clips whose midpoints stay over the interpolation budget at the capped frame rate, or whose
    rate was lowered to fit the texture (no midpoint figure: the texture, not the budget, chose)."""
    out = []
    for clip, g in zip(clips, grids, strict=True):
        if not g.capped:
            continue
        if g.midpoint is None:
            note = "between-frame error above budget; raise --max-size or bake fewer clips"
        else:
            note = "what the frame-rate cap leaves between frames"
        out.append(
            BakeWarning(
                "frame-rate-cap",
                f"clip '{clip.name}': {g.reason} ({note})",
                g.midpoint["max"] if g.midpoint else 0.0,
                {"clip": clip.name, "multiple": g.multiple, "rate": g.grid.rate},
            )
        )
    return out


def root_range_warnings(curves, clips, rest_world, diag, tol: Tolerances) -> list[BakeWarning]:
    """The shaders add the ramp Δ · phase in float32 (a few ulps of Δ): a loop travelling so far
    that this moves vertices beyond ``texture_drift_rel`` is flagged (keep would store the same
    distance in the texels, float32 at best: move the instance by Δ on the CPU instead)."""
    eps = float(np.finfo(np.float32).eps)
    radius = float(np.hypot(rest_world[:, 0], rest_world[:, 2]).max(initial=0.0))
    limit = tol.texture_drift_rel * float(np.min(diag[diag > 0], initial=np.inf))
    out = []
    for clip, curve in zip(clips, curves, strict=True):
        d = curve.displacement
        err = 2 * eps * (np.hypot(d[0], d[1]) + abs(d[2]) * radius)
        if err > limit:
            out.append(
                BakeWarning(
                    "root-motion-range",
                    f"clip '{clip.name}' travels {np.hypot(d[0], d[1]):.6g} scene units per loop: the "
                    f"shaders' float32 root motion is within {err:.3g} of it (tolerance {limit:.3g}); "
                    "move the instance by the displacement per loop on the CPU",
                    err,
                )
            )
    return out


def fit_warnings(fits, errors, names, tol: Tolerances, scene_diag: float, mode: str) -> list[BakeWarning]:
    residual = np.max(np.concatenate([f.residual for f in fits]), axis=0)
    mirrored = np.any(np.concatenate([f.mirrored for f in fits]), axis=0)
    bad = np.flatnonzero((residual > tol.transform_fit) | mirrored)
    if not len(bad):
        return []
    worst = max(float(e.fit.max()) for e in errors)
    listed = ", ".join(names[b] for b in bad[:8]) + (f" and {len(bad) - 8} more" if len(bad) > 8 else "")
    kinds = "mirroring" if mirrored.any() else "non-uniform scale or shear"
    return [
        BakeWarning(
            "transform-fit",
            f"{len(bad)} bones hold {kinds} that {TEXEL_LAYOUTS[mode].holds_name} cannot ({listed}); "
            f"largest resulting vertex error {worst:.3g} scene units ({worst / max(scene_diag, 1e-30):.2e} "
            f"of the diagonal{', DQS deformation included' if mode == 'dqs' else ''}); --mode matrix "
            "holds it exactly",
            worst,
            {"bones": [names[b] for b in bad]},
        )
    ]


def attribute_warnings(character: Character) -> list[BakeWarning]:
    """Source vertex attributes the encoded mesh cannot keep, and materials that needed them."""
    dropped: dict[str, int] = {}
    for mesh in character.meshes:
        for bp in mesh.primitives:
            for name in bp.source.dropped_attributes:
                dropped[name] = dropped.get(name, 0) + 1
    out = []
    if dropped:
        names = ", ".join(f"{k} ({n} primitives)" for k, n in sorted(dropped.items()))
        out.append(
            BakeWarning(
                "dropped-attributes",
                f"vertex attributes not carried to the encoded mesh: {names}; COLOR_0 and TEXCOORD_1 "
                "hold the packed skin",
                float(sum(dropped.values())),
                {"attributes": sorted(dropped)},
            )
        )
    mats = character.scene.materials
    used = {bp.source.material for m in character.meshes for bp in m.primitives}
    for i, mat in enumerate(getattr(mats, "materials", []) or []):
        sets = _texcoord_sets(mat)
        if i in used and sets - {0}:
            out.append(
                BakeWarning(
                    "material-texcoord",
                    f"material '{mat.name or i}' samples TEXCOORD_{max(sets)}, which now holds "
                    "bone indices; its textures will read the wrong UVs",
                    1.0,
                )
            )
    return out


def _texcoord_sets(material) -> set[int]:
    """Every texCoord index the material's texture references use."""
    refs = [material.normalTexture, material.occlusionTexture, material.emissiveTexture]
    pbr = material.pbrMetallicRoughness
    if pbr is not None:
        refs += [pbr.baseColorTexture, pbr.metallicRoughnessTexture]
    return {r.texCoord or 0 for r in refs if r is not None}
