"""Read a UsdSkel character (.usd, .usda, .usdc, .usdz) into a :class:`~bonevat.model.Scene`.

Everything is read through Pixar's own UsdSkel API (``usd-core``, the ``usd`` extra), never by
parsing the layers: ``UsdSkel.Cache`` finds the SkelRoot's bindings, ``SkeletonQuery`` gives the
joint order, topology, bind and rest transforms, ``SkinningQuery`` each bound mesh's influences
(jointIndices / jointWeights of any elementSize, constant ones expanded to every point, the
mesh's own ``skel:joints`` order) and its geomBindTransform, and ``AnimQuery`` each SkelAnimation's
joint transforms at its time samples, in the animation's own joint order.

The model this becomes, so that bonevat's glTF-spec evaluation is UsdSkel's skinning:

* node 0 is the Skeleton prim at its local-to-world transform; joint ``j`` is node ``1 + j``, a
  child of its topology parent (or of node 0), its rest local transform the skeleton's
  restTransforms (or, where none are authored, the local transforms of the bind pose);
* one skin over every joint, ``IBM_j = bindTransforms_j⁻¹``; each mesh is a root node on that skin
  whose points are carried through its geomBindTransform ``G`` on reading. So a skinned point is
  ``Σ w_j · L2W_skel · S_j(t) · B_j⁻¹ · G · p``: UsdSkel's linear blend skinning in skeleton space,
  taken to the world by the skeleton's transform, as ``UsdSkelBakeSkinning`` does;
* each SkelAnimation is a clip (the Skeleton's bound ``skel:animationSource`` first, then every
  other SkelAnimation of the stage that animates its joints, such as alternative takes), its joints
  matched to the skeleton's by joint path as UsdSkel's ``AnimMapper`` does; joints it does not
  animate hold the rest pose. Keys are the time samples over ``timeCodesPerSecond``, LINEAR: USD
  interpolates vectors linearly and quaternions by slerp, as glTF's LINEAR does.

Face-varying normals and texture coordinates split points into render vertices as a glTF exporter
would; :func:`mesh_vertices` says which point each vertex comes from (the USD reference uses it).
A Skeleton under a SkelRoot that skins no mesh makes an animation-only source: its clips join
another source's skeleton (:mod:`bonevat.combine`). Meshes under the SkelRoot that move rigidly
without the Skeleton (Blender's bone-parented objects) are rigid parts (:mod:`bonevat.io.usd_rigid`):
each a joint of its own, appended to the skin after the Skeleton's, keyed in the bound clip.
``metersPerUnit``, ``upAxis`` and ``timeCodesPerSecond`` are recorded in ``Scene.source_info``;
positions stay in the stage's units and axes. A Skeleton prim whose transform moves over the
time line is keyed (node 0) in the bound clip as rigid parts are. What is not baked (blend shapes,
other skeletons, meshes outside a binding) is named in the scene's notes.
"""

from __future__ import annotations

import hashlib
import re
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bonevat.anim.transforms import compose_trs, decompose_trs, normal_matrix
from bonevat.errors import InputError
from bonevat.model import Channel, Clip, Mesh, Node, Primitive, Scene, Skin

SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
INSTALL_HINT = "pip install 'bonevat[usd]'"
#: Largest coordinate accepted, as for glTF (see :data:`bonevat.io.gltf_reader.MAX_COORDINATE`).
MAX_COORDINATE = 1e12
#: Most time samples one SkelAnimation may hold (a day at 24 codes per second).
MAX_SAMPLES = 2_073_600


def _pxr(path: Path):
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdUtils  # noqa: F401
    except ImportError:
        raise InputError(path, "reading USD needs Pixar's usd-core", INSTALL_HINT) from None
    import pxr

    return pxr


def _usd_message(exc: Exception) -> str:
    """The first quoted reason of a ``Tf.ErrorException`` (its text is a list of C++ locations)."""
    found = re.findall(r": '([^']*)'", str(exc))
    return found[0] if found else (str(exc).strip().splitlines() or ["unreadable"])[0]


def _gf(m) -> np.ndarray:
    """A Gf matrix (row vectors, translation in the last row) → (4, 4) float64, column vectors."""
    return np.array(m, dtype=np.float64).reshape(4, 4).T


def _gfs(ms) -> np.ndarray:
    """A VtMatrix4dArray → (N, 4, 4) float64, column vectors."""
    a = np.array(ms, dtype=np.float64)
    return a.reshape(-1, 4, 4).transpose(0, 2, 1)


def _check_layers(pxr, path: Path) -> None:
    """Refuse a root layer that composes a layer from outside its own folder (or a missing one)
    before the stage is composed, so that nothing outside the source's folder is read."""
    Sdf = pxr.Sdf
    folder = path.resolve().parent
    seen: set[str] = set()
    todo = [str(path.resolve())]
    while todo:
        current = todo.pop()
        if current in seen:
            continue
        seen.add(current)
        try:
            layer = Sdf.Layer.FindOrOpen(current)
        except pxr.Tf.ErrorException as exc:
            raise InputError(path, f"is not a readable USD file ({_usd_message(exc)})") from None
        if layer is None:
            raise InputError(path, f"cannot open layer {Path(current).name}")
        in_package = "[" in current or current.lower().endswith(".usdz")
        for dep in layer.GetCompositionAssetDependencies():
            if not dep:
                continue
            if in_package:  # a relative path inside a .usdz resolves inside the package
                if Path(dep).is_absolute() or ".." in Path(dep).parts or ":" in dep.split("[")[0]:
                    raise InputError(path, f"composes the layer '{dep}' from outside its package")
                continue
            target = Path(dep) if Path(dep).is_absolute() else Path(current).parent / dep
            target = target.resolve()
            if not target.is_relative_to(folder):
                raise InputError(
                    path, f"composes the layer '{dep}' from outside its folder, which bonevat does not read"
                )
            if not target.is_file():
                what = "is not a regular file" if target.exists() else "does not exist"
                raise InputError(path, f"composes the layer '{dep}', which {what}")
            todo.append(str(target))


def check_source(path: Path) -> None:
    """Refuse ``path`` unless it is a USD file that exists and usd-core is installed (without
    importing it: the stage is read in the USD worker). Raises InputError."""
    import importlib.util

    if path.suffix.lower() not in SUFFIXES:
        raise InputError(
            path, f"unsupported file type '{path.suffix}'", "USD files end in .usd/.usda/.usdc/.usdz"
        )
    if not path.is_file():
        raise InputError(path, "does not exist" if not path.exists() else "is not a file")
    if importlib.util.find_spec("pxr") is None:
        raise InputError(path, "reading USD needs Pixar's usd-core", INSTALL_HINT)


def open_stage(path: str | Path):
    """(pxr, Usd.Stage) of ``path``. Raises InputError naming the file."""
    from bonevat.io.usd_open import check_composed

    path = Path(path)
    check_source(path)
    pxr = _pxr(path)
    _check_layers(pxr, path)
    try:
        stage = pxr.Usd.Stage.Open(str(path))
    except pxr.Tf.ErrorException as exc:
        raise InputError(path, f"is not a readable USD file ({_usd_message(exc)})") from None
    if stage is None:
        raise InputError(path, "is not a readable USD file")
    check_composed(stage, path)
    return pxr, stage


@dataclass
class SkelBinding:
    """What of the stage is baked: one Skeleton and the meshes bound to it."""

    skel_root: object
    skeleton: object
    skel_query: object
    skinning: list  # UsdSkel.SkinningQuery of each baked mesh
    cache: object
    notes: list[str]
    #: (SkelRoot prim, Skeleton, SkinningQuery list) of every other Skeleton that skins a mesh
    others: list = field(default_factory=list)


def find_binding(pxr, stage, path: Path) -> SkelBinding:
    """The first SkelRoot's first Skeleton that skins a mesh (else its first Skeleton, with no
    meshes: an animation-only source). Raises InputError."""
    UsdSkel, Usd = pxr.UsdSkel, pxr.Usd
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    if not roots:
        raise InputError(
            path, "has no SkelRoot: nothing skinned to bake", "UsdSkel characters sit under a SkelRoot"
        )
    cache = UsdSkel.Cache()
    notes: list[str] = []
    found = []
    for prim in roots:
        root = UsdSkel.Root(prim)
        cache.Populate(root, Usd.TraverseInstanceProxies())
        for binding in cache.ComputeSkelBindings(root, Usd.TraverseInstanceProxies()):
            targets = [q for q in binding.GetSkinningTargets() if q.HasJointInfluences()]
            if targets:
                found.append((prim, binding.GetSkeleton(), targets))
    # The Skeleton that skins the most points is the character; the others (Blender writes a
    # one-joint Skeleton beside each mesh whose shape keys it exports) are the reader's to place
    # (bonevat.io.usd_rigid) or to name in the notes.
    chosen = max(found, key=lambda f: sum(_point_count(pxr, q.GetPrim()) for q in f[2]), default=None)
    others = [f for f in found if f is not chosen]
    if chosen is None:
        # No bound mesh: a Skeleton under a SkelRoot is an animation-only source (its clips join
        # another source's skeleton); a lone source is refused when the character is built.
        for prim in roots:
            skels = [p for p in Usd.PrimRange(prim) if p.IsA(UsdSkel.Skeleton)]
            if skels:
                chosen = (prim, UsdSkel.Skeleton(skels[0]), [])
                break
    if chosen is None:
        raise InputError(path, "has no Skeleton under its SkelRoot: nothing to bake")
    prim, skeleton, targets = chosen
    query = cache.GetSkelQuery(skeleton)
    if not query:
        raise InputError(path, f"Skeleton {skeleton.GetPath()} is invalid (UsdSkel cannot query it)")
    ok, why = query.GetTopology().Validate()
    if not ok:
        raise InputError(path, f"Skeleton {skeleton.GetPath()} has an invalid joint hierarchy ({why})")
    return SkelBinding(prim, skeleton, query, targets, cache, notes, others)


def _point_count(pxr, prim) -> int:
    """How many points a skinned prim has (0 for one without points)."""
    attr = pxr.UsdGeom.PointBased(prim).GetPointsAttr() if prim.IsA(pxr.UsdGeom.PointBased) else None
    value = attr.Get(pxr.Usd.TimeCode.EarliestTime()) if attr else None
    return 0 if value is None else len(value)


def _finite(a: np.ndarray, what: str, path: Path, limit: float = MAX_COORDINATE) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        raise InputError(path, f"{what} holds NaN or infinity")
    if a.size and np.abs(a).max() > limit:
        raise InputError(path, f"{what} reaches {np.abs(a).max():.3g}, beyond ±{limit:g}")
    return a


def _joint_names(order: list[str]) -> list[str]:
    """Node names of the joints: the last element of each joint path, the whole path where the
    last element is not unique (combine matches joints across sources by these names)."""
    leaves = [j.rsplit("/", 1)[-1] for j in order]
    counts = {n: leaves.count(n) for n in leaves}
    return [leaf if counts[leaf] == 1 else full for leaf, full in zip(leaves, order, strict=True)]


@contextmanager
def usd_diagnostics(path: Path):
    """Collect USD's warnings while the block runs instead of letting them print to stderr (a
    registered diagnostic delegate replaces USD's own printing); yields the list they land in."""
    pxr = _pxr(path)
    delegate = pxr.UsdUtils.CoalescingDiagnosticDelegate()
    found: list[str] = []
    try:
        yield found
    finally:
        for d in delegate.TakeUncoalescedDiagnostics():
            found.append(str(d.commentary))
        del delegate


def read_usd(path: str | Path) -> Scene:
    """Read ``path`` into a Scene. Raises InputError naming the file for anything unbakeable.
    USD's own warnings about the stage become notes of the scene. The file is read in a confined
    worker process (:mod:`bonevat.io.usd_open`), which runs :func:`read_usd_here`."""
    from bonevat.io.usd_open import contained_call

    path = Path(path)
    check_source(path)
    return contained_call(path, "bonevat.io.usd_reader:read_usd_here")


def read_usd_here(path: str | Path) -> Scene:
    """:func:`read_usd` in this process (the USD worker's side)."""
    path = Path(path)
    with usd_diagnostics(path) as diagnostics:
        scene = _read_usd(path)
    for text in list(dict.fromkeys(diagnostics))[:8]:
        scene.notes.append(f"USD: {text}")
    return scene


def _read_usd(path: Path) -> Scene:
    pxr, stage = open_stage(path)
    Usd, UsdGeom = pxr.Usd, pxr.UsdGeom
    binding = find_binding(pxr, stage, path)
    notes = list(binding.notes)
    query, skeleton = binding.skel_query, binding.skeleton
    skel_path = skeleton.GetPath()
    order = [str(j) for j in query.GetJointOrder()]
    if not order:
        raise InputError(path, f"Skeleton {skel_path} has no joints")
    parents = np.asarray(query.GetTopology().GetParentIndices(), dtype=np.int64)

    binds_attr = skeleton.GetBindTransformsAttr().Get()
    if binds_attr is None or len(binds_attr) != len(order):
        got = 0 if binds_attr is None else len(binds_attr)
        raise InputError(path, f"Skeleton {skel_path} has {got} bindTransforms for {len(order)} joints")
    binds = _joint_matrices(binds_attr, f"Skeleton {skel_path} bindTransforms", order, path)
    rest_attr = skeleton.GetRestTransformsAttr().Get()
    if rest_attr is not None and len(rest_attr) == len(order):
        rest = _joint_matrices(rest_attr, f"Skeleton {skel_path} restTransforms", order, path)
    else:
        if rest_attr is not None and len(rest_attr):
            raise InputError(
                path, f"Skeleton {skel_path} has {len(rest_attr)} restTransforms for {len(order)} joints"
            )
        rest = binds.copy()  # the bind pose, as local transforms
        for j, p in enumerate(parents):
            if p >= 0:
                rest[j] = np.linalg.inv(binds[p]) @ binds[j]
        notes.append(
            f"Skeleton {skel_path} has no restTransforms; joints no animation drives hold the bind pose"
        )
    for j, b in enumerate(binds):
        if abs(np.linalg.det(b[:3, :3])) <= 1e-12 * max(float(np.abs(b[:3, :3]).max()), 1e-300) ** 3:
            raise InputError(path, f"Skeleton {skel_path} bind transform of joint '{order[j]}' is singular")

    skel_world = _finite(skeleton_world(pxr, skeleton.GetPrim()), "the Skeleton's transform", path)

    names = _joint_names(order)
    nodes = [_node(skeleton.GetPrim().GetName(), -1, skel_world)]
    for j in range(len(order)):
        nodes.append(_node(names[j], 1 + int(parents[j]) if parents[j] >= 0 else 0, rest[j]))
    for i, n in enumerate(nodes):
        if n.parent >= 0:
            nodes[n.parent].children.append(i)
    skin = Skin(skeleton.GetPrim().GetName(), np.arange(1, 1 + len(order)), np.linalg.inv(binds))

    index_of = {j: k for k, j in enumerate(order)}
    meshes: list[Mesh] = []
    roots = [0]
    for sq in binding.skinning:
        prim = sq.GetPrim()
        if not prim.IsA(UsdGeom.Mesh):
            notes.append(f"{prim.GetTypeName()} {prim.GetPath()} is skinned but not a Mesh; not baked")
            continue
        mv = mesh_vertices(pxr, sq, path)
        joint_order = sq.GetJointOrder()
        if joint_order is None or len(joint_order) == 0:
            to_skel = np.arange(len(order))
        else:
            missing = [str(j) for j in joint_order if str(j) not in index_of]
            if missing:
                raise InputError(
                    path,
                    f"mesh {prim.GetPath()} skel:joints names joints the Skeleton lacks: "
                    f"{', '.join(missing[:4])}",
                )
            to_skel = np.array([index_of[str(j)] for j in joint_order], dtype=np.int64)
        joints, weights = mv.joints, mv.weights
        live = weights > 0
        if np.any(live & ((joints < 0) | (joints >= len(to_skel)))):
            raise InputError(
                path, f"mesh {prim.GetPath()} jointIndices reach beyond its {len(to_skel)} joints"
            )
        joints = np.where(live, to_skel[np.clip(joints, 0, len(to_skel) - 1)], 0)
        if sq.GetSkinningMethod() == "dualQuaternion":
            notes.append(
                f"mesh {prim.GetPath()} is skinned with dual quaternions in USD; bake with --mode dqs"
            )
        if sq.HasBlendShapes():
            notes.append(f"mesh {prim.GetPath()} has blend shapes, which are not baked")
        g = _gf(sq.GetGeomBindTransform())
        pos = mv.positions @ g[:3, :3].T + g[:3, 3]
        nrm = None
        if mv.normals is not None:
            nrm = mv.normals @ normal_matrix(g[:3, :3]).T
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
        prim_data = Primitive(
            positions=pos,
            normals=nrm,
            uv0=mv.uv0,
            joints=joints,
            weights=weights,
            indices=mv.indices,
            dropped_attributes=mv.dropped,
        )
        meshes.append(Mesh(prim.GetName(), [prim_data]))
        nodes.append(
            Node(
                prim.GetName(),
                -1,
                np.eye(4),
                np.zeros(3),
                np.array([0.0, 0, 0, 1]),
                np.ones(3),
                mesh=len(meshes) - 1,
                skin=0,
            )
        )
        roots.append(len(nodes) - 1)
    rigid = _rigid_parts(pxr, binding, nodes, meshes, skin, roots, path, notes) if meshes else {}
    placed = {sq.GetPrim().GetPath() for sq in binding.skinning} | set(rigid)
    placed |= {sq.GetPrim().GetPath() for _root, _skel, targets in binding.others for sq in targets}
    for prim in Usd.PrimRange(binding.skel_root):
        if prim.IsA(UsdGeom.Mesh) and prim.GetPath() not in placed:
            notes.append(f"mesh {prim.GetPath()} is not skinned by {skel_path}; not baked")
    for root, skel, _targets in binding.others:
        if root != binding.skel_root:
            notes.append(
                f"Skeleton {skel.GetPath()} and its meshes are not baked "
                "(bonevat bakes one skeleton per source)"
            )

    tcps = float(stage.GetTimeCodesPerSecond())
    if not (np.isfinite(tcps) and tcps > 0):
        raise InputError(path, f"timeCodesPerSecond is {tcps}, not a positive number")
    clips = _read_clips(pxr, stage, binding, order, tcps, path, notes)
    _moving_transforms(pxr, binding, clips, rigid, tcps, path, notes)
    raw = path.read_bytes()
    return Scene(
        path=str(path),
        sha256=hashlib.sha256(raw).hexdigest(),
        nodes=nodes,
        meshes=meshes,
        skins=[skin],
        clips=clips,
        roots=roots,
        materials=None,
        notes=notes,
        source_info={
            "format": "usd",
            "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
            "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
            "time_codes_per_second": tcps,
            "skeleton": str(skel_path),
        },
    )


def skeleton_world(pxr, prim) -> np.ndarray:
    """The Skeleton prim's local-to-world transform (4, 4), column vectors, as baked: at the
    earliest time code, where an xformOp's time samples win over its default (exporters such as
    Blender's write a SkelRoot's transform as time samples alone, which the default time misses)."""
    cache = pxr.UsdGeom.XformCache(pxr.Usd.TimeCode.EarliestTime())
    return _gf(cache.GetLocalToWorldTransform(prim))


#: A joint's bind or rest transform must be affine (UsdSkel skins with ``TransformAffine``, which
#: ignores the last column of a row-vector GfMatrix4d): the homogeneous part within this of
#: (0, 0, 0, 1), relative to the matrix's largest entry, as for a glTF node matrix
#: (:data:`bonevat.io.gltf_reader.AFFINE_TOLERANCE`). Exporters that store float32 matrices as
#: doubles leave it a float32 ulp away (Blender 5.0: 1.00000012); it is set to (0, 0, 0, 1).
AFFINE_TOLERANCE = 1e-6


def _joint_matrices(values, what: str, order: list[str], path: Path) -> np.ndarray:
    """bindTransforms / restTransforms as (N, 4, 4) column-vector matrices, each affine exactly.
    Raises InputError naming the first joint whose matrix is not affine."""
    m = _finite(_gfs(values), what, path)
    scale = np.maximum(np.abs(m).max(axis=(1, 2)), 1.0)
    off = np.abs(m[:, 3] - (0.0, 0.0, 0.0, 1.0)).max(axis=1)
    bad = np.flatnonzero(off > AFFINE_TOLERANCE * scale)
    if len(bad):
        j = int(bad[0])
        raise InputError(
            path,
            f"{what} of joint '{order[j]}' is not affine (its homogeneous part is "
            f"{np.round(m[j, 3], 6).tolist()}, UsdSkel requires (0, 0, 0, 1))",
        )
    m[:, 3] = (0.0, 0.0, 0.0, 1.0)
    return m


def _rigid_parts(pxr, binding, nodes, meshes, skin, roots, path: Path, notes) -> dict:
    """Add each rigid part (:mod:`bonevat.io.usd_rigid`) to the scene: a root joint node at the
    part's rest transform (``L2W(anchor) · C`` at the earliest time), appended to the skin, and
    the mesh node below it. Returns {prim path: (the part, its joint node)}."""
    from bonevat.io.usd_rigid import part_transforms, rigid_parts

    out = {}
    taken = {n.name for n in nodes}
    parts, part_notes = rigid_parts(pxr, binding)
    notes.extend(part_notes)
    for part in parts:
        prim = part.prim
        where = f"mesh {prim.GetPath()}"
        rest = _finite(part_transforms(pxr, part, [])[0], f"{where} transform", path)
        if abs(np.linalg.det(rest[:3, :3])) <= 1e-12 * max(float(np.abs(rest[:3, :3]).max()), 1e-300) ** 3:
            notes.append(f"{where} is not skinned by the character and its transform is singular; not baked")
            continue
        try:
            mv = mesh_vertices(pxr, None, path, prim=prim)
        except InputError as exc:  # a mesh outside the binding never stops the bake
            notes.append(
                f"{where} is not skinned by the character and not readable ({exc.problem}); not baked"
            )
            continue
        name = prim.GetName() if prim.GetName() not in taken else str(prim.GetPath())
        taken.add(name)
        joint = len(nodes)
        nodes.append(_node(name, -1, rest))
        roots.append(joint)
        skin.joints = np.append(skin.joints, joint)
        skin.inverse_binds = np.concatenate([skin.inverse_binds, np.linalg.inv(rest)[None]])
        meshes.append(Mesh(prim.GetName(), [_primitive(mv.positions, mv.normals, mv.uv0, None, None, mv)]))
        eye = np.eye(4)
        nodes.append(Node(prim.GetName(), joint, eye, np.zeros(3), np.array([0.0, 0, 0, 1]), np.ones(3)))
        nodes[-1].mesh = len(meshes) - 1
        nodes[joint].children.append(len(nodes) - 1)
        out[prim.GetPath()] = (part, joint)
    if out:
        notes.append(f"{len(out)} meshes the Skeleton does not skin move rigidly; baked as rigid parts")
    return out


def _primitive(positions, normals, uv0, joints, weights, mv: MeshVertices) -> Primitive:
    return Primitive(
        positions=positions,
        normals=normals,
        uv0=uv0,
        joints=joints,
        weights=weights,
        indices=mv.indices,
        dropped_attributes=mv.dropped,
    )


def _moving_transforms(pxr, binding, clips, rigid: dict, tcps: float, path: Path, notes) -> None:
    """Keys of every transform that moves over the stage's time line, the Skeleton prim's
    (node 0) and each rigid part's, at their time samples, in the clip of the Skeleton's bound
    SkelAnimation (they play with it); other clips hold them at rest."""
    from bonevat.io.usd_rigid import RigidPart, part_transforms, time_codes

    skel = binding.skeleton.GetPrim()
    moving = [(RigidPart(skel, skel, np.eye(4)), 0, str(skel.GetPath()))]
    moving += [(part, joint, str(p)) for p, (part, joint) in rigid.items()]
    moving = [
        (part, joint, where, codes)
        for part, joint, where in moving
        if len(codes := time_codes(pxr, part.anchor)) > 1
    ]
    if not moving:
        return
    bound = binding.skel_query.GetAnimQuery()
    first = bound.GetPrim() if bound else None
    if first is None or not clips or clips[0].name not in (first.GetName(), str(first.GetPath())):
        notes.append(
            f"{len(moving)} transforms move over time (the Skeleton's or rigid parts'), but no "
            "SkelAnimation is bound to key them in: their first time samples are baked"
        )
        return
    for part, joint, where, codes in moving:
        local = _finite(part_transforms(pxr, part, codes), f"the transform of {where}", path)
        trs = [decompose_trs(m) for m in local]
        again = np.stack([compose_trs(*v) for v in trs])
        if np.abs(again - local).max() > 1e-6 * max(1.0, float(np.abs(local).max())):
            notes.append(f"{where} moves with shear, which its keys (T, R, S) do not hold")
        times = np.asarray(codes, dtype=np.float64) / tcps
        for k, name in enumerate(("translation", "rotation", "scale")):
            clips[0].channels.append(Channel(joint, name, "LINEAR", times, np.stack([v[k] for v in trs])))


def _node(name: str, parent: int, matrix: np.ndarray) -> Node:
    t, r, s = decompose_trs(matrix)
    return Node(name, parent, matrix, t, r, s)


@dataclass
class MeshVertices:
    """A USD mesh as render vertices (before the geomBindTransform).

    positions : (V, 3); normals : (V, 3) or None; uv0 : (V, 2) or None (V flipped to glTF's
    top-left origin); joints, weights : (V, N); indices : (I,) uint32 triangles;
    point : (V,) int64, the USD point each vertex comes from
    """

    positions: np.ndarray
    normals: np.ndarray | None
    uv0: np.ndarray | None
    joints: np.ndarray
    weights: np.ndarray
    indices: np.ndarray
    point: np.ndarray
    dropped: list[str]


def _primvar(pxr, prim, name: str, count_points: int, count_corners: int, width: int):
    """(values, interpolation) of primvar ``name`` flattened to one row per point (vertex,
    varying) or per face corner (faceVarying); (None, reason) when absent or not usable."""
    pv = pxr.UsdGeom.PrimvarsAPI(prim).GetPrimvar(name)
    if not pv or not pv.HasValue():
        return None, None
    values = pv.ComputeFlattened()
    if values is None:
        return None, None
    a = np.array(values, dtype=np.float64).reshape(len(values), -1)
    interp = pv.GetInterpolation()
    rows = {"vertex": count_points, "varying": count_points, "faceVarying": count_corners}.get(interp)
    if rows is None or a.shape != (rows, width) or not np.all(np.isfinite(a)):
        return None, f"primvars:{name} ({interp}, {a.shape[0]} × {a.shape[1] if a.ndim > 1 else 1})"
    return a, interp


def mesh_vertices(pxr, sq, path: Path, prim=None) -> MeshVertices:
    """The render vertices of the mesh of SkinningQuery ``sq``, with its influences per vertex
    (or of the unskinned Mesh ``prim`` where ``sq`` is None: every vertex on index 0, weight 1)."""
    UsdGeom, Usd = pxr.UsdGeom, pxr.Usd
    prim = sq.GetPrim() if sq is not None else prim
    mesh = UsdGeom.Mesh(prim)
    where = f"mesh {prim.GetPath()}"
    pts = mesh.GetPointsAttr().Get(Usd.TimeCode.Default())
    if pts is None or len(pts) == 0:
        pts = mesh.GetPointsAttr().Get(Usd.TimeCode.EarliestTime())
    if pts is None or len(pts) == 0:
        raise InputError(path, f"{where} has no points")
    points = _finite(np.array(pts, dtype=np.float64).reshape(-1, 3), f"{where} points", path)
    counts = np.array(mesh.GetFaceVertexCountsAttr().Get() or [], dtype=np.int64)
    corners = np.array(mesh.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int64)
    if counts.sum() != len(corners) or np.any(counts < 0):
        raise InputError(
            path, f"{where} faceVertexCounts sum to {int(counts.sum())} for {len(corners)} indices"
        )
    if len(corners) and (corners.min() < 0 or corners.max() >= len(points)):
        raise InputError(path, f"{where} faceVertexIndices reach point {int(corners.max())} of {len(points)}")
    dropped: list[str] = []
    normals, n_interp = _primvar(pxr, prim, "normals", len(points), len(corners), 3)
    if normals is None and n_interp is None:
        raw = mesh.GetNormalsAttr().Get(Usd.TimeCode.Default())
        if raw is not None and len(raw):
            a = np.array(raw, dtype=np.float64).reshape(-1, 3)
            n_interp = mesh.GetNormalsInterpolation()
            rows = {"vertex": len(points), "varying": len(points), "faceVarying": len(corners)}.get(n_interp)
            normals = a if a.shape[0] == rows and np.all(np.isfinite(a)) else None
            if normals is None:
                dropped.append(f"normals ({n_interp})")
    elif normals is None:
        dropped.append(n_interp)
    uv, uv_interp = _primvar(pxr, prim, "st", len(points), len(corners), 2)
    if uv is None and uv_interp is not None:
        dropped.append(uv_interp)

    # One render vertex per distinct (point, face-varying values) corner, in order of first use,
    # and every point no face uses after them (UsdSkel skins it too).
    keys = [corners[:, None].astype(np.float64)]
    if normals is not None and n_interp == "faceVarying":
        keys.append(normals)
    if uv is not None and uv_interp == "faceVarying":
        keys.append(uv)
    if len(keys) > 1:
        _, first, inverse = np.unique(
            np.concatenate(keys, axis=1), axis=0, return_index=True, return_inverse=True
        )
        inverse = inverse.reshape(-1)
        rank = np.empty(len(first), dtype=np.int64)
        rank[np.argsort(first, kind="stable")] = np.arange(len(first))
        corner_vertex = rank[inverse]
        corner_of_vertex = np.sort(first)
        point = corners[corner_of_vertex]
        unused = np.setdiff1d(np.arange(len(points)), corners)
        point = np.concatenate([point, unused])
    else:
        corner_vertex = corners
        corner_of_vertex = None
        point = np.arange(len(points))

    def per_vertex(values, interp):
        if values is None:
            return None
        if interp == "faceVarying":
            out = np.zeros((len(point), values.shape[1]))
            out[: len(corner_of_vertex)] = values[corner_of_vertex]
            return out
        return values[point]

    nrm = per_vertex(normals, n_interp)
    if nrm is not None:
        nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
    uv0 = per_vertex(uv, uv_interp)
    if uv0 is not None:
        uv0 = np.stack([uv0[:, 0], 1.0 - uv0[:, 1]], axis=1)  # USD st: origin bottom-left

    # Triangles: a fan per polygon, wound as the mesh's orientation says (glTF is right-handed).
    tris = []
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(counts) else np.zeros(0, np.int64)
    for n in np.unique(counts):
        if n < 3:
            continue
        s = starts[counts == n]
        for k in range(1, n - 1):
            tris.append(np.stack([s, s + k, s + k + 1], axis=1))
    if mesh.GetOrientationAttr().Get() == "leftHanded":
        tris = [t[:, ::-1] for t in tris]
    tri_corners = np.concatenate(tris) if tris else np.zeros((0, 3), np.int64)
    # keep polygons in file order
    if len(tri_corners):
        tri_corners = tri_corners[np.argsort(tri_corners[:, 0], kind="stable")]
    indices = corner_vertex[tri_corners].reshape(-1).astype(np.uint32)
    if np.any(counts < 3):
        dropped.append(f"{int(np.count_nonzero(counts < 3))} faces of fewer than 3 points")

    if sq is None:
        one = np.ones((len(point), 1))
        return MeshVertices(
            points[point], nrm, uv0, np.zeros((len(point), 1), np.int64), one, indices, point, dropped
        )
    influences = sq.ComputeVaryingJointInfluences(len(points), Usd.TimeCode.Default())
    if not influences:
        raise InputError(path, f"{where} jointIndices / jointWeights do not match its {len(points)} points")
    idx, wts = influences
    width = sq.GetNumInfluencesPerComponent()
    idx = np.array(idx, dtype=np.int64)
    wts = np.array(wts, dtype=np.float64)
    if width < 1 or len(idx) != width * len(points) or len(wts) != len(idx):
        raise InputError(path, f"{where} has {len(idx)} joint influences for {len(points)} points × {width}")
    wts = _finite(wts, f"{where} jointWeights", path, limit=1e6)
    if np.any(wts < 0):
        raise InputError(path, f"{where} jointWeights holds negative weights ({int((wts < 0).sum())})")
    joints = idx.reshape(-1, width)[point]
    weights = wts.reshape(-1, width)[point]
    return MeshVertices(points[point], nrm, uv0, joints, weights, indices, point, dropped)


def _read_clips(pxr, stage, binding: SkelBinding, order, tcps, path, notes) -> list[Clip]:
    UsdSkel = pxr.UsdSkel
    index_of = {j: k for k, j in enumerate(order)}
    bound = binding.skel_query.GetAnimQuery()
    anims = [bound.GetPrim()] if bound else []
    anims += [p for p in stage.Traverse() if p.IsA(UsdSkel.Animation) and (not bound or p != anims[0])]
    clips, names = [], set()
    for prim in anims:
        aq = binding.cache.GetAnimQuery(UsdSkel.Animation(prim))
        if not aq:
            notes.append(f"SkelAnimation {prim.GetPath()} cannot be read by UsdSkel; not baked")
            continue
        anim_order = [str(j) for j in aq.GetJointOrder()]
        mapped = [(a, index_of[j]) for a, j in enumerate(anim_order) if j in index_of]
        unknown = [j for j in anim_order if j not in index_of]
        if not mapped:
            if prim == (bound.GetPrim() if bound else None):
                notes.append(f"SkelAnimation {prim.GetPath()} animates none of the Skeleton's joints")
            continue
        if unknown:
            notes.append(
                f"SkelAnimation {prim.GetPath()} animates {len(unknown)} joints the Skeleton lacks; ignored"
            )
        codes = list(aq.GetJointTransformTimeSamples())
        if len(codes) > MAX_SAMPLES:
            raise InputError(
                path, f"SkelAnimation {prim.GetPath()} has {len(codes)} time samples, more than {MAX_SAMPLES}"
            )
        samples = [pxr.Usd.TimeCode(c) for c in codes] or [pxr.Usd.TimeCode.Default()]
        ts, rs, ss = [], [], []
        for code in samples:
            got = aq.ComputeJointLocalTransformComponents(code)
            if not got:
                raise InputError(
                    path,
                    f"SkelAnimation {prim.GetPath()} has translations, rotations or scales "
                    f"that do not match its {len(anim_order)} joints",
                )
            t, r, s = got
            if not (len(t) == len(r) == len(s) == len(anim_order)):
                raise InputError(
                    path,
                    f"SkelAnimation {prim.GetPath()} has {len(t)} translations, {len(r)} "
                    f"rotations and {len(s)} scales for {len(anim_order)} joints",
                )
            ts.append(np.array(t, dtype=np.float64).reshape(-1, 3))
            rs.append(np.array(r, dtype=np.float64).reshape(-1, 4))  # (x, y, z, w), as glTF
            ss.append(np.array(s, dtype=np.float64).reshape(-1, 3))
        what = f"SkelAnimation {prim.GetPath()}"
        t_all = _finite(np.stack(ts), f"{what} translations", path)
        r_all = _finite(np.stack(rs), f"{what} rotations", path, limit=1e6)
        s_all = _finite(np.stack(ss), f"{what} scales", path)
        if np.any(np.linalg.norm(r_all, axis=-1) < 1e-6):
            raise InputError(path, f"{what} has a zero-length rotation")
        times = np.array(codes if codes else [0.0], dtype=np.float64) / tcps
        channels = []
        for a, j in mapped:
            for name, values in (("translation", t_all), ("rotation", r_all), ("scale", s_all)):
                channels.append(Channel(1 + j, name, "LINEAR", times, values[:, a]))
        name = prim.GetName()
        if name in names:
            name = str(prim.GetPath())
        names.add(name)
        clips.append(Clip(name, channels, float(times[0]), float(times[-1]), source=str(path)))
    return clips
