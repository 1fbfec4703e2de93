"""The bake: a source file in, a bone texture, encoded meshes and their metadata out (in memory).

:func:`bake` is pure apart from reading the source; :mod:`bonevat.output` writes the result.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bonevat.accuracy import ClipError, VertexSet, clip_errors, diagonals, lod_errors, mesh_offsets
from bonevat.combine import combine
from bonevat.decode import skin_matrices, unpack_influences
from bonevat.encode.bones import ENCODERS
from bonevat.encode.layout import (
    FIRST_FRAME_ROW,
    IMPLEMENTED_MODES,
    PIVOT_ROW,
    TEXEL_LAYOUTS,
    InfluenceLayout,
    influence_layout_for,
)
from bonevat.encode.optweights import choose_roundings
from bonevat.encode.skin import (
    InfluenceStats,
    encode_skin,
    influence_warnings,
    merge_stats,
    strongest_influences,
)
from bonevat.encode.texture import TextureLayout, TextureTooLarge, assemble, plan_texture
from bonevat.engines import check_engines
from bonevat.errors import BakeWarning, InputError
from bonevat.rig import Character
from bonevat.rootmotion import (
    ROOT_MOTION_MODES,
    in_place,
    residual_drift,
    root_bone,
    root_curve,
    root_params,
    slot_texels,
    travels,
)
from bonevat.sample import frame_grid, rest_deltas, sample_deltas
from bonevat.tolerances import DEFAULT, Tolerances

PRECISIONS = ("half", "float", "auto")
HALF_MAX = float(np.finfo(np.float16).max)


@dataclass(frozen=True)
class BakeOptions:
    """What to bake and how. Defaults are what ``bonevat bake`` uses."""

    mode: str = "lbs"
    fps: float = 30.0
    clips: tuple[str, ...] | None = None
    precision: str = "auto"
    max_size: int = 8192
    name: str | None = None
    rebind: bool = False
    weight_bits: int = 8
    #: engine profiles to write (``bonevat.engines``): None = every engine that can hold the bake;
    #: a tuple = these, each of which must hold it
    engines: tuple[str, ...] | None = None
    #: auto | keep | extract (``bonevat.rootmotion``): auto extracts when some clip travels
    root_motion: str = "auto"
    progress: bool = False
    tolerances: Tolerances = DEFAULT


@dataclass
class EncodedPrimitive:
    """A static primitive ready to write: arrays in output dtypes.

    positions, normals : (V, 3) float32; tangents : (V, 4) float32; uv0 : (V, 2) float32
    attributes : packed skin, {"COLOR_0": (V, 4) uint8, "TEXCOORD_1": (V, 2) float32, ...}
    """

    positions: np.ndarray
    normals: np.ndarray | None
    tangents: np.ndarray | None
    uv0: np.ndarray | None
    attributes: dict[str, np.ndarray]
    indices: np.ndarray | None
    material: int | None
    mode: int


@dataclass
class EncodedMesh:
    name: str
    rigid: bool
    primitives: list[EncodedPrimitive]

    @property
    def vertex_count(self) -> int:
        return sum(len(p.positions) for p in self.primitives)


@dataclass
class BakedClip:
    """A clip in the texture. first_row : texture row of frame 0; start : source time of frame 0.

    closed : the last pose repeats the first, so a loop period is the duration; an open clip loops
    with one more frame interval that blends its last pose into its first.
    """

    name: str
    first_row: int
    frames: int
    rate: float
    duration: float
    start: float
    closed: bool
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    mesh_bounds: list[tuple[np.ndarray, np.ndarray]]
    #: (x, z, yaw) over one loop when the bake extracts root motion, else None
    root_displacement: np.ndarray | None = None

    @property
    def period(self) -> float:
        """Seconds of one loop (see :class:`bonevat.decode.ClipRows`)."""
        if self.frames < 2:
            return 0.0
        return self.duration if self.closed else self.duration + 1.0 / self.rate


@dataclass
class BakeResult:
    name: str
    options: BakeOptions
    character: Character
    layout: TextureLayout
    image: np.ndarray
    precision: str
    influences: InfluenceLayout
    clips: list[BakedClip]
    meshes: list[EncodedMesh]
    diagonals: np.ndarray
    scene_diagonal: float
    influence_stats: InfluenceStats
    texture_drift: float
    fit_error: float
    warnings: list[BakeWarning] = field(default_factory=list)
    #: index of the root-motion bone when the bake extracts root motion (its curve is the slot
    #: after the last bone), else None
    root_bone: int | None = None
    #: per mesh, the influence LODs' errors (:func:`bonevat.accuracy.lod_errors`)
    lod_error: list[dict] = field(default_factory=list)

    @property
    def texture_bytes(self) -> int:
        return int(self.image.nbytes)

    @property
    def vertex_vat_bytes(self) -> int:
        """What classic vertex VAT needs for the same meshes and frames (see :func:`vertex_vat_bytes`)."""
        return vertex_vat_bytes(sum(m.vertex_count for m in self.meshes), sum(c.frames for c in self.clips))

    @property
    def vertex_attribute_bytes(self) -> int:
        return int(sum(a.nbytes for m in self.meshes for p in m.primitives for a in p.attributes.values()))


#: Classic vertex VAT (the SideFX soft-body layout): per vertex per frame, an RGBA16F position
#: texel and an RGBA16F normal texel.
VERTEX_VAT_BYTES_PER_VERTEX_FRAME = 2 * 4 * 2


def vertex_vat_bytes(vertices: int, frames: int) -> int:
    """Bytes of vertex-VAT textures for ``vertices`` over ``frames``: V × F × (8 + 8)."""
    return vertices * frames * VERTEX_VAT_BYTES_PER_VERTEX_FRAME


def _progress(options: BakeOptions, total: int, desc: str):
    from tqdm import tqdm

    enabled = options.progress and sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, disable=not enabled, leave=False)


def _select_clips(character: Character, options: BakeOptions):
    clips = character.scene.clips
    path = character.scene.path
    if not clips:
        raise InputError(path, "has no animation to bake", "bonevat bakes skinned meshes with clips")
    if options.clips is None:
        return clips
    by_name = {c.name: c for c in clips}
    missing = [n for n in options.clips if n not in by_name]
    if missing:
        raise InputError(
            path, f"has no clip named {', '.join(map(repr, missing))}", f"clips are: {', '.join(by_name)}"
        )
    return [by_name[n] for n in dict.fromkeys(options.clips)]


def _encode_meshes(character: Character, layout: InfluenceLayout, bits: int = 8, deltas=None):
    """Encoded meshes, their VertexSet and influence stats. deltas : (F, B, 4, 4) sampled poses, or
    None: with them 8-bit weights are rounded for the least position error over those poses
    (:mod:`bonevat.encode.optweights`), else by largest remainder."""
    meshes, bones, weights, pos, owner, stats = [], [], [], [], [], []
    for mi, mesh in enumerate(character.meshes):
        prims = []
        for bp in mesh.primitives:
            b, w, st = strongest_influences(bp.bones, bp.weights)
            q = None if deltas is None or bits != 8 else choose_roundings(bp.positions, b, w, deltas, bits)
            attrs = encode_skin(b, w, layout, bits, q)
            db, dw = unpack_influences(
                attrs["COLOR_0"], attrs["TEXCOORD_1"], attrs.get("TEXCOORD_2"), layout.name
            )
            src = bp.source
            prims.append(
                EncodedPrimitive(
                    positions=bp.positions.astype(np.float32),
                    normals=None if bp.normals is None else bp.normals.astype(np.float32),
                    tangents=None if bp.tangents is None else bp.tangents.astype(np.float32),
                    uv0=None if src.uv0 is None else src.uv0.astype(np.float32),
                    attributes=attrs,
                    indices=src.indices,
                    material=src.material,
                    mode=src.mode,
                )
            )
            bones.append(db)
            weights.append(dw.astype(np.float64))
            pos.append(bp.positions)
            owner.append(np.full(len(bp.positions), mi))
            stats.append((st, mesh.rigid))
        meshes.append(EncodedMesh(mesh.name, mesh.rigid, prims))
    vs = VertexSet(np.concatenate(pos), np.concatenate(bones), np.concatenate(weights), np.concatenate(owner))
    return meshes, vs, merge_stats(stats)


def _round_to(image: np.ndarray, precision: str) -> np.ndarray:
    return image.astype(np.float16 if precision == "half" else np.float32)


def bake(source: str | Path | Sequence[str | Path], options: BakeOptions = BakeOptions()) -> BakeResult:
    """Bake ``source`` (a .glb/.gltf, or several sharing one skeleton: meshes and animation-only
    files, see :mod:`bonevat.combine`) with ``options``. Raises InputError for unbakeable input."""
    sources = [source] if isinstance(source, str | Path) else list(source)
    if not sources:
        raise InputError("bake", "no source given")
    source = sources[0]
    if options.mode not in IMPLEMENTED_MODES:
        raise InputError(
            source, f"mode '{options.mode}' is not available yet", f"modes: {', '.join(IMPLEMENTED_MODES)}"
        )
    if options.precision not in PRECISIONS:
        raise InputError(source, f"unknown precision '{options.precision}'", "use half, float or auto")
    if not options.fps > 0:
        raise InputError(source, f"fps must be positive, not {options.fps}")
    if options.root_motion not in ROOT_MOTION_MODES:
        raise InputError(source, f"unknown root motion '{options.root_motion}'", "use auto, keep or extract")
    tol = options.tolerances
    character = combine(sources, rebind=options.rebind, tol=tol)
    path = character.scene.path
    sk = character.skeleton
    warnings = list(character.warnings)
    clips = _select_clips(character, options)
    try:
        influences = influence_layout_for(sk.count)
    except ValueError as exc:
        raise InputError(path, str(exc)) from None
    if options.weight_bits not in (8, 16):
        raise InputError(source, f"weights are stored in 8 or 16 bits, not {options.weight_bits}")
    warnings += check_engines(options.engines, influences.name, options.weight_bits, options.mode, path)
    grids = [frame_grid(c, options.fps) for c in clips]
    total_frames = sum(g.count for g in grids)
    try:
        vertices = sum(len(bp.positions) for m in character.meshes for bp in m.primitives)
        slots = vertices if options.mode == "vertex" else sk.count
        layout = plan_texture(options.mode, slots, total_frames, options.max_size)
        sampled = [sample_deltas(character, c, g.times) for c, g in zip(clips, grids, strict=True)]
        # the weights are rounded for the sampled poses (the vertex mode skins without them)
        poses = np.concatenate(sampled) if options.mode != "vertex" else None
        meshes, vs, stats = _encode_meshes(character, influences, options.weight_bits, poses)
        rest = rest_deltas(character)
        diag = diagonals(vs, rest, len(meshes))
        rest_world = skin_matrices(vs.positions, vs.bones, vs.weights, rest)
        scene_diag = float(np.linalg.norm(rest_world.max(0) - rest_world.min(0)))
        offsets = mesh_offsets(vs, len(meshes))
        root = _root_motion_bone(options, sk, sampled, scene_diag)
        if root is not None:  # the root curve's slot after the last bone
            layout = plan_texture(options.mode, slots + 1, total_frames, options.max_size)
    except TextureTooLarge as exc:
        raise InputError(path, str(exc), "raise --max-size, lower --fps or bake fewer clips") from None

    pivots = sk.pivots
    encode = ENCODERS[options.mode] if options.mode != "vertex" else rig_vertices(character).encoder()
    all_texels, all_deltas, fits, curves = [], [], [], []
    with _progress(options, total_frames, "sampling") as bar:
        for grid, deltas in zip(grids, sampled, strict=True):
            if root is not None:
                deltas, curve = _extract_root(deltas, root, pivots, vs, tol.loop_gap_rel * scene_diag)
                curves.append(curve)
            texels, fit = encode(deltas, pivots)
            if root is not None:
                texels = np.concatenate([texels, slot_texels(curve.residual, texels.shape[2])], axis=1)
            all_deltas.append(deltas)
            all_texels.append(texels)
            fits.append(fit)
            bar.update(grid.count)
    slot_pivots = (
        np.vstack([pivots, np.zeros((layout.bones - len(pivots), 3))]) if root is not None else pivots
    )
    image64 = assemble(layout, slot_pivots, np.concatenate(all_texels))

    # Which precision: measure the drift of half, fall back to float when it is over tolerance.
    overflow = not np.all(np.abs(image64) <= HALF_MAX)
    candidates = ["half", "float"] if options.precision == "auto" else [options.precision]
    if options.precision == "half" and overflow:
        raise InputError(
            path,
            f"bone transforms reach {np.abs(image64).max():.6g}, beyond float16's {HALF_MAX:g}",
            "bake with --precision float",
        )
    if overflow and "half" in candidates:
        candidates.remove("half")
    stored_images = {p: _round_to(image64, p) for p in candidates}
    px, py = layout.address(PIVOT_ROW, np.arange(min(sk.count, layout.bones)))
    stored_pivots = {p: img[py, px, :3] for p, img in stored_images.items()}
    # every candidate precision is measured in one pass: the exact and fitted skins are shared
    errors_by: dict[str, list[ClipError]] = {p: [] for p in candidates}
    row = FIRST_FRAME_ROW
    with _progress(options, total_frames, "measuring") as bar:
        for grid, deltas, texels in zip(grids, all_deltas, all_texels, strict=True):
            rows = np.arange(row, row + grid.count)
            stored = {p: (_gather(img, layout, rows), stored_pivots[p]) for p, img in stored_images.items()}
            for p, err in clip_errors(vs, deltas, texels, pivots, stored, offsets, options.mode).items():
                errors_by[p].append(err)
            row += grid.count
            bar.update(grid.count)
    names = [m.name for m in meshes]
    precision = candidates[0]
    over = _drift_over(errors_by[precision], offsets, diag, names, tol)
    if root is not None and not over:
        over = _root_drift_over(stored_images[precision], layout, curves, rest_world, diag, tol)
    if root is not None:
        warnings.extend(_root_range_warnings(curves, clips, rest_world, diag, tol))
    if options.precision == "auto" and precision == "half" and over:
        message = f"float16 would move {over}; baked as float32"
        warnings.append(BakeWarning("precision-auto", message, 1.0, loss=False))
        precision = "float"
        over = ""
    errors = errors_by[precision]
    stored_image = stored_images[precision]
    if overflow and options.precision == "auto":
        warnings.append(
            BakeWarning(
                "precision-auto",
                "bone transforms exceed float16's range; baked as float32",
                float(np.abs(image64).max()),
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
    warnings.extend(_fit_warnings(fits, errors, sk.names, tol, scene_diag, options.mode))
    warnings.extend(influence_warnings(stats, tol))
    warnings.extend(_attribute_warnings(character))

    baked_clips = []
    row = FIRST_FRAME_ROW
    for clip, grid, err in zip(clips, grids, errors, strict=True):
        closed = grid.count > 1 and err.loop_gap <= tol.loop_gap_rel * scene_diag
        curve = curves[len(baked_clips)] if root is not None else None
        if curve is not None:  # the curve's ramp was cut for this closedness: keep the two in step
            closed = curve.closed
        baked_clips.append(
            BakedClip(
                clip.name,
                row,
                grid.count,
                grid.rate,
                clip.duration,
                clip.start,
                closed,
                err.bounds_min.min(axis=0),
                err.bounds_max.max(axis=0),
                list(zip(err.bounds_min, err.bounds_max, strict=True)),
                None if curve is None else curve.displacement,
            )
        )
        row += grid.count

    return BakeResult(
        name=options.name or Path(path).stem,
        options=options,
        character=character,
        layout=layout,
        image=stored_image,
        precision=precision,
        influences=influences,
        clips=baked_clips,
        meshes=meshes,
        diagonals=diag,
        scene_diagonal=scene_diag,
        influence_stats=stats,
        texture_drift=drift,
        fit_error=fit_err,
        warnings=warnings,
        root_bone=root,
        lod_error=lod_errors(errors, offsets, diag),
    )


def _root_motion_bone(options: BakeOptions, sk, sampled: list[np.ndarray], scene_diag: float) -> int | None:
    """The bone whose ground motion is extracted, or None to keep root motion in the bones: keep,
    the vertex baseline, or auto where no clip travels (:func:`bonevat.rootmotion.travels`)."""
    if options.root_motion == "keep" or options.mode == "vertex":
        return None
    root = root_bone(sk.parents)
    if options.root_motion == "auto" and not any(
        travels(root_params(d[:, root], sk.pivots[root]), scene_diag) for d in sampled
    ):
        return None
    return root


def _extract_root(deltas, root: int, pivots, vs: VertexSet, gap_tolerance: float):
    """In-place deltas of a clip and its root curve; closed as the bake judges it (the loop gap of
    the exact skins of the first and last in-place frames)."""
    params = root_params(deltas[:, root], pivots[root])
    moved = in_place(deltas, params)
    ends = skin_matrices(vs.positions, vs.bones, vs.weights, moved[[0, -1]])
    gap = float(np.linalg.norm(ends[1] - ends[0], axis=1).max()) if len(vs.positions) else 0.0
    closed = len(deltas) > 1 and gap <= gap_tolerance
    return moved, root_curve(params, closed)


def _root_drift_over(image, layout: TextureLayout, curves, rest_world, diag, tol: Tolerances) -> str:
    """'' when the stored root curve moves vertices within ``texture_drift_rel`` of the smallest
    mesh diagonal, else what is over, in words (vertices within the rest pose's ground radius)."""
    radius = float(np.hypot(rest_world[:, 0], rest_world[:, 2]).max(initial=0.0))
    row, worst = FIRST_FRAME_ROW, 0.0
    for curve in curves:
        rows = np.arange(row, row + len(curve.residual))
        x, y = layout.address(rows, layout.bones - 1, 0)
        worst = max(worst, residual_drift(curve.residual, image[y, x, :3], radius))
        row += len(rows)
    limit = tol.texture_drift_rel * float(np.min(diag[diag > 0], initial=np.inf))
    if worst <= limit:
        return ""
    return f"the root motion curve by up to {worst:.3g} scene units (tolerance {limit:.3g})"


def _root_range_warnings(curves, clips, rest_world, diag, tol: Tolerances) -> list[BakeWarning]:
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


@dataclass(frozen=True)
class RigVertices:
    """Every bound vertex as the rig skins it (all influences, weights as given), in bake order:
    what ``--mode vertex`` bakes per frame. positions, normals : (V, 3); bones, weights : (V, N)."""

    positions: np.ndarray
    normals: np.ndarray
    bones: np.ndarray
    weights: np.ndarray

    def encoder(self):
        from bonevat.encode.bones import encode_vertex

        return lambda deltas, pivots: encode_vertex(
            deltas, self.positions, self.normals, self.bones, self.weights
        )


def rig_vertices(character: Character) -> RigVertices:
    prims = [bp for m in character.meshes for bp in m.primitives]
    width = max(bp.bones.shape[1] for bp in prims)
    return RigVertices(
        np.concatenate([bp.positions for bp in prims]),
        np.concatenate(
            [bp.normals if bp.normals is not None else np.zeros_like(bp.positions) for bp in prims]
        ),
        np.concatenate([np.pad(bp.bones, ((0, 0), (0, width - bp.bones.shape[1]))) for bp in prims]),
        np.concatenate([np.pad(bp.weights, ((0, 0), (0, width - bp.weights.shape[1]))) for bp in prims]),
    )


def _gather(image: np.ndarray, layout: TextureLayout, rows: np.ndarray) -> np.ndarray:
    """(R, B, T, 4) texels of ``rows`` from a texture image."""
    bone = np.arange(layout.bones)
    k = np.arange(layout.texels_per_bone)
    x, y = layout.address(rows[:, None, None], bone[None, :, None], k[None, None, :])
    return image[y, x]


def _drift_over(
    errors: list[ClipError], offsets: np.ndarray, diag: np.ndarray, names: list[str], tol: Tolerances
) -> str:
    """'' when texture drift is within tolerance for every mesh, else what is over, in words.

    Per mesh: each vertex's worst drift over every clip, relative to the mesh's diagonal; its max
    and its 99th percentile must meet ``texture_drift_rel`` and ``texture_drift_p99_rel``.
    """
    worst = np.max(np.stack([e.stored for e in errors]), axis=0)
    for m, name in enumerate(names):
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


def _fit_warnings(fits, errors, names, tol: Tolerances, scene_diag: float, mode: str) -> list[BakeWarning]:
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


def _attribute_warnings(character: Character) -> list[BakeWarning]:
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
