"""Mesh LODs on the one bone texture (bonevat.lod): the meshoptimizer call, generated LODs of the
real assets, what they keep in place, the files and metadata they are written as, and bad input.

Every LOD vertex is a LOD-0 vertex copied, never recomputed, so the checks of skin and vertex data
are exact equalities (tolerance 0): any difference is a vertex the LOD did not take from LOD 0.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import asset, validate_gltf

from bonevat.bake import BakeOptions, bake
from bonevat.cli import main
from bonevat.decode import evaluate, unpack_influences
from bonevat.io.bake_reader import lod_files, read_bake
from bonevat.io.gltf_container import load_document
from bonevat.lod.authored import lod_name
from bonevat.lod.generate import Locks, generate, locked, shared_positions, weld
from bonevat.lod.levels import LOCK_CHOICES
from bonevat.lod.simplify import MAX_ATTRIBUTES, simplify_with_attributes
from bonevat.output import write_bake

FRACTIONS = (0.5, 0.2, 0.05)
GOLDEN = Path(__file__).parent / "golden" / "bake_without_lods.json"


# --- the ctypes call -------------------------------------------------------------------------


def grid(n: int, height=None):
    """An n×n vertex grid over [-1, 1]² (z = height(x, y)), two triangles per cell."""
    u, v = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    z = np.zeros_like(u) if height is None else height(u, v)
    pos = np.stack([u.ravel(), v.ravel(), z.ravel()], axis=1)
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            tris += [a, a + n, a + 1, a + 1, a + n, a + n + 1]
    return pos, np.array(tris, np.uint32)


def test_a_flat_grid_simplifies_to_its_two_corner_triangles():
    """Known result: a planar square's every collapse costs nothing, so with no error allowed
    (1e-6 of the extents) meshoptimizer reaches the 2-triangle target exactly, on the 4 corners,
    with a resulting error of 0."""
    pos, idx = grid(11)
    none = np.zeros((len(pos), 1))
    r = simplify_with_attributes(idx, pos, none, np.zeros(1), None, 6, target_error=1e-6)
    assert len(r.indices) == 6
    assert sorted(set(r.indices.tolist())) == [0, 10, 110, 120]
    assert r.error == 0.0


def test_the_error_limit_reaches_the_library_as_a_float():
    """On a curved grid (z = (x² + y²)/2) the limit decides how far it goes: 1e-4 of the extents
    stops before any collapse that bends the surface, 1.0 lets it reach the 2-triangle target.
    A limit passed as anything but a C float would not separate the two."""
    pos, idx = grid(20, lambda u, v: 0.5 * (u * u + v * v))
    none = np.zeros((len(pos), 1))
    tight = simplify_with_attributes(idx, pos, none, np.zeros(1), None, 6, target_error=1e-4)
    loose = simplify_with_attributes(idx, pos, none, np.zeros(1), None, 6, target_error=1.0)
    assert len(tight.indices) > len(idx) // 2 and tight.error <= 1e-4
    assert len(loose.indices) == 6 and loose.error > 1e-4


def test_a_locked_vertex_stays_and_attributes_hold_collapses_back():
    pos, idx = grid(11)
    none = np.zeros((len(pos), 1))
    lock = np.zeros(len(pos), bool)
    lock[60] = True  # the centre
    r = simplify_with_attributes(idx, pos, none, np.zeros(1), lock, 6, target_error=1e-6)
    assert 60 in r.indices and len(r.indices) > 6
    # an attribute that varies across the flat grid makes collapses cost: it stops short
    ramp = (pos[:, :1] ** 2) * 10
    r = simplify_with_attributes(idx, pos, ramp, np.ones(1), None, 6, target_error=1e-3)
    assert len(r.indices) > 6


def test_the_package_function_cannot_pass_the_float_and_ours_refuses_what_c_would_not_check():
    """The PyPI binding (meshoptimizer 0.2.30a0) declares no argtypes for
    meshopt_simplifyWithAttributes, so ctypes cannot pass its float target_error: the reason
    bonevat declares the signature itself. Ours checks what the C code only asserts."""
    import meshoptimizer

    pos, idx = grid(4)
    with pytest.raises(ctypes.ArgumentError):
        meshoptimizer.simplify_with_attributes(
            np.zeros_like(idx), idx, pos.astype(np.float32), np.zeros((len(pos), 1), np.float32),
            np.zeros(1, np.float32), target_index_count=6, target_error=0.01,
        )  # fmt: skip
    many = MAX_ATTRIBUTES + 1
    with pytest.raises(ValueError, match="attributes"):
        simplify_with_attributes(idx, pos, np.zeros((len(pos), many)), np.ones(many), None, 6)
    with pytest.raises(ValueError, match="out of range"):
        simplify_with_attributes(idx + 100, pos, np.zeros((len(pos), 1)), np.ones(1), None, 6)


def test_a_closed_part_the_simplifier_would_empty_keeps_its_triangles():
    """meshoptimizer collapses a tetrahedron asked for one triangle to nothing (0 indices); an
    empty primitive is not valid glTF, so the LOD keeps the part as it was."""
    from types import SimpleNamespace

    from bonevat.baked import EncodedMesh, EncodedPrimitive

    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    idx = np.array([0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3], np.uint32)
    none = np.zeros((4, 1))
    assert len(simplify_with_attributes(idx, pos, none, np.zeros(1), None, 3).indices) == 0
    skin = {"COLOR_0": np.zeros((4, 4), np.uint8), "TEXCOORD_1": np.zeros((4, 2), np.float32)}
    prim = EncodedPrimitive(pos, None, None, None, skin, idx, None, 4)
    bound = SimpleNamespace(bones=np.zeros((4, 1), np.int64), weights=np.ones((4, 1)))
    (lod,) = generate([EncodedMesh("tetra", True, [prim])], [[bound]], 0.25)
    assert lod.triangles == 4 and lod.mesh.vertex_count == 4


# --- generated LODs of the real assets ---------------------------------------------------------


@pytest.fixture(scope="module")
def cesium(tmp_path_factory):
    """CesiumMan baked by the CLI with --lods 0.5,0.2,0.05 (every lock on)."""
    out = tmp_path_factory.mktemp("lods") / "cesium"
    assert main(["bake", str(asset("CesiumMan")), "-o", str(out), "--lods", "0.5,0.2,0.05"]) == 0
    return out


@pytest.fixture(scope="module")
def soldier():
    """Soldier (49 bones: the skin vectors are projected to fit 32 attributes), one clip."""
    return bake(asset("Soldier"), BakeOptions(clips=("Walk",), lods=FRACTIONS, lod_lock="none"))


def test_the_lod_files_and_metadata_follow_the_contract(cesium):
    meta = json.loads((cesium / "bonevat.json").read_text())
    levels = meta["mesh_lods"]["levels"]
    assert [(lv["level"], lv["file"], lv["requested"], lv["source"]) for lv in levels] == [
        (k, f"CesiumMan_LOD{k}.glb", f, "generated") for k, f in enumerate(FRACTIONS, 1)
    ]
    files = read_bake(cesium)
    (item,) = meta["meshes"]["items"]
    lod0_tris = sum(len(p.indices) // 3 for _, prims in files.meshes for p in prims)
    for lv, entry in zip(levels, item["lods"], strict=True):
        lod = lod_files(files, lv["level"])
        assert [n for n, _ in lod.meshes] == [n for n, _ in files.meshes]
        (prim,) = lod.meshes[0][1]
        assert entry["level"] == lv["level"]
        assert entry["vertices"] == len(prim.positions)
        assert entry["triangles"] == len(prim.indices) // 3
        assert entry["reached"] == pytest.approx(entry["triangles"] / lod0_tris, rel=1e-12)
        assert entry["vertex_attribute_bytes"] == prim.color.nbytes + prim.uv1.nbytes
        assert entry["vertices"] < item["vertices"]
    # no second texture: the folder holds one EXR
    assert sorted(p.name for p in cesium.glob("*.exr")) == ["CesiumMan.exr"]


def test_a_lod_glb_has_the_main_glb_structure_in_pygltflib_and_the_validator(cesium):
    import pygltflib

    main_glb = pygltflib.GLTF2().load(str(cesium / "CesiumMan.glb"))
    names = []
    for k in range(1, len(FRACTIONS) + 1):
        path = cesium / f"CesiumMan_LOD{k}.glb"
        names.append(path)
        lod = pygltflib.GLTF2().load(str(path))
        assert [n.name for n in lod.nodes] == [n.name for n in main_glb.nodes]
        assert [m.name for m in lod.meshes] == [m.name for m in main_glb.meshes]
        assert lod.materials == main_glb.materials and lod.asset.extras == main_glb.asset.extras
        for pm, pl in zip(main_glb.meshes[0].primitives, lod.meshes[0].primitives, strict=True):
            assert _present(pm.attributes) == _present(pl.attributes)
            for key in ("COLOR_0", "TEXCOORD_1"):
                am, al = (
                    main_glb.accessors[getattr(pm.attributes, key)],
                    lod.accessors[getattr(pl.attributes, key)],
                )
                assert (am.componentType, am.type, am.normalized) == (
                    al.componentType,
                    al.type,
                    al.normalized,
                )
    reports = validate_gltf(*names)
    for rep in reports:
        assert rep["errors"] == 0, rep["messages"]


def _present(attributes) -> set[str]:
    return {k for k, v in vars(attributes).items() if v is not None}


def _rows(prim) -> np.ndarray:
    """One byte row per vertex: everything the GLB stores for it."""
    parts = [prim.positions, prim.normals, prim.color, prim.uv1]
    return np.concatenate([np.ascontiguousarray(a).reshape(len(a), -1).view(np.uint8) for a in parts], axis=1)


def test_every_lod_vertex_is_a_lod0_vertex_and_skins_exactly_as_it(cesium):
    """Read back from the files alone: each LOD vertex's stored data (position, normal, COLOR_0,
    TEXCOORD_1) is some LOD-0 vertex's byte for byte, so its decoded bones and weights are that
    vertex's, and bonevat.decode skins it to the same point at every sampled time."""
    files = read_bake(cesium)
    (lod0,) = files.meshes[0][1]
    rows0 = {bytes(r): i for i, r in enumerate(_rows(lod0))}
    layout = files.meta["meshes"]["influences"]["layout"]
    b0, w0 = unpack_influences(lod0.color, lod0.uv1, lod0.uv2, layout)
    clip = files.meta["clips"][0]
    times = [0.0, clip["duration"] / 3, clip["duration"] * 0.77]
    skinned0 = [evaluate(files, 0, t)[0] for t in times]
    for level in range(1, len(FRACTIONS) + 1):
        lod = lod_files(files, level)
        (prim,) = lod.meshes[0][1]
        source = np.array([rows0.get(bytes(r), -1) for r in _rows(prim)])
        assert np.all(source >= 0), f"LOD{level}: {int((source < 0).sum())} vertices are not LOD-0 vertices"
        b, w = unpack_influences(prim.color, prim.uv1, prim.uv2, layout)
        np.testing.assert_array_equal(b, b0[source])
        np.testing.assert_array_equal(w, w0[source])
        for t, want in zip(times, skinned0, strict=True):
            np.testing.assert_array_equal(evaluate(lod, 0, t)[0], want[source])


def test_the_requested_fractions_are_reached_where_nothing_is_locked(soldier):
    """Soldier's body with --lod-lock none: every level reaches its target, round(fraction ×
    triangles). meshoptimizer 0.23 (simplifier.cpp, performEdgeCollapses) stops once the triangles
    its collapses removed reach the goal, and one edge collapse removes the two triangles beside
    the edge: the count lands on the target or one below."""
    body = soldier.meshes[0].name
    for lv in soldier.mesh_lods:
        item = next(m for m in lv.items if m.mesh.name == body)
        assert item.target_triangles == round(lv.requested * item.lod0_triangles)
        assert item.target_triangles - 1 <= item.triangles <= item.target_triangles
    assert not [w for w in soldier.warnings if w.code == "lod-unreached"]


def test_every_item_keeps_its_skin_in_the_projected_case(soldier):
    """49 bones: the simplifier saw the weights projected; the written skin is still LOD 0's."""
    for lv in soldier.mesh_lods:
        for mesh, item in zip(soldier.meshes, lv.items, strict=True):
            for p0, pl in zip(mesh.primitives, item.primitives, strict=True):
                for key, values in p0.attributes.items():
                    np.testing.assert_array_equal(pl.primitive.attributes[key], values[pl.source_vertices])
                np.testing.assert_array_equal(pl.primitive.positions, p0.positions[pl.source_vertices])


def test_an_unreached_fraction_warns_with_the_figure_reached(cesium, capsys):
    """CesiumMan with every lock on cannot go below ~0.43 of its triangles: the bake says so in a
    warning naming the figure, the same one bonevat.json records."""
    meta = json.loads((cesium / "bonevat.json").read_text())
    got = {w["message"] for w in meta["warnings"] if w["message"].startswith("mesh 'Cesium_Man' LOD")}
    for entry, fraction in zip(meta["meshes"]["items"][0]["lods"], FRACTIONS, strict=True):
        unreached = entry["triangles"] > round(fraction * 4672)
        said = [m for m in got if m.startswith(f"mesh 'Cesium_Man' LOD{entry['level']}:")]
        assert bool(said) == unreached
        if said:
            assert f"reached {entry['reached']:.3f}" in said[0] and f"not the {fraction} asked" in said[0]
    assert any(e["reached"] > 0.2 for e in meta["meshes"]["items"][0]["lods"])  # the case is exercised


# --- what the simplifier keeps in place --------------------------------------------------------


@pytest.fixture(scope="module")
def cesium_result():
    return bake(asset("CesiumMan"), BakeOptions())


def _lock_kept(result, locks: Locks, fraction=0.2):
    """(vertices the locks name, how many of them a LOD at ``fraction`` lost)."""
    mesh, bound = result.meshes[0], result.character.meshes[0].primitives
    p, bp = mesh.primitives[0], bound[0]
    welded = weld(p)[p.indices]
    named = np.flatnonzero(locked(p, bp, welded, Locks(), shared_positions(result.meshes)))
    (lod,) = generate(result.meshes, [bound], fraction, locks)
    kept = set(lod.primitives[0].source_vertices.tolist())
    return named, sum(int(v) not in kept for v in named)


def test_seams_and_bone_boundaries_stay_where_they_are(cesium_result):
    """Every vertex on a UV/normal seam or on an edge across which the strongest bone changes is in
    the LOD; with the locks off the same LOD loses some of them (so the check can fail)."""
    named, lost = _lock_kept(cesium_result, Locks())
    assert len(named) > 100 and lost == 0
    _, lost_unlocked = _lock_kept(cesium_result, Locks(seams=False, bone_boundaries=False))
    assert lost_unlocked > 0


def test_soft_locks_hold_while_the_target_allows_then_give_way(cesium_result):
    """--lod-lock soft: at 0.5 the locks alone reach the target, so the LOD is the strict one
    (the same triangles); at 0.2, where the strict locks stop near 0.43 of the triangles, the
    boundaries give way and the target is reached (the count on it or one below, as above)."""
    bound = [cesium_result.character.meshes[0].primitives]
    (strict,) = generate(cesium_result.meshes, bound, 0.5, LOCK_CHOICES["all"])
    (soft,) = generate(cesium_result.meshes, bound, 0.5, LOCK_CHOICES["soft"])
    assert strict.triangles <= strict.target_triangles
    np.testing.assert_array_equal(soft.primitives[0].source_vertices, strict.primitives[0].source_vertices)
    np.testing.assert_array_equal(soft.mesh.primitives[0].indices, strict.mesh.primitives[0].indices)
    (strict,) = generate(cesium_result.meshes, bound, 0.2, LOCK_CHOICES["all"])
    (soft,) = generate(cesium_result.meshes, bound, 0.2, LOCK_CHOICES["soft"])
    assert strict.triangles > strict.target_triangles
    assert soft.target_triangles - 1 <= soft.triangles <= soft.target_triangles


def test_a_bone_boundary_is_an_edge_between_two_strongest_bones(cesium_result):
    """The bone lock alone names exactly the ends of the edges whose two vertices have different
    strongest bones (recounted here from the rig's weights)."""
    p, bp = cesium_result.meshes[0].primitives[0], cesium_result.character.meshes[0].primitives[0]
    welded = weld(p)[p.indices]
    lock = locked(p, bp, welded, Locks(seams=False), set())
    major = bp.bones[np.arange(len(bp.bones)), bp.weights.argmax(axis=1)]
    want = set()
    for a, b, c in welded.reshape(-1, 3):
        for x, y in ((a, b), (b, c), (c, a)):
            if major[x] != major[y]:
                want |= {int(x), int(y)}
    assert set(np.flatnonzero(lock).tolist()) == want and want


# --- bad input and the bake without LODs -------------------------------------------------------


@pytest.mark.parametrize(
    "lods, says",
    [
        ("1.2", "fraction 1.2 (LOD1) is outside (0, 1)"),
        ("0.5,0", "fraction 0.0 (LOD2) is outside (0, 1)"),
        ("1", "fraction 1.0 (LOD1) is outside (0, 1)"),
        ("nan", "fraction nan (LOD1) is outside (0, 1)"),
        ("0.2,0.5", "must decrease: LOD2 (0.5) is not below LOD1 (0.2)"),
        ("0.5,0.5", "must decrease: LOD2 (0.5) is not below LOD1 (0.5)"),
        ("0.5,half", "'half' is not a number"),
    ],
)
def test_bad_lods_are_one_line_exit_2_and_nothing_written(tmp_path, capsys, lods, says):
    out = tmp_path / "out"
    assert main(["bake", str(asset("RiggedSimple")), "-o", str(out), "--lods", lods]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and "Traceback" not in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


#: Figures in bonevat.json are float64 reductions; numpy picks its SIMD kernels per CPU, so another
#: machine may sum in another order: at most n·ε relative for n terms, under 1e-9 for the ~10⁶ terms
#: of these reductions (ε = 2.2e-16). The GLB and EXR hold rounded values (uint8 weights, float16
#: texels) and are compared byte for byte.
FIGURE_REL = 1e-9
#: The influence-LOD figures (``lod_error``) are measured by skinning in float32, as the shaders do,
#: and the decoder implementation the accuracy pass takes (compiled or BLAS, as the bake's size and
#: bonevat.jit decide) sums in its own order: within float32 rounding of each other, 64 ulps
#: relative (2^-24 each), not float64's.
FLOAT32_FIGURE_REL = 64 * 2.0**-24


def _differences(got, want, where="") -> list[str]:
    """Where two parsed bonevat.json trees differ: keys, types, strings and integers exactly,
    floats within FIGURE_REL."""
    if isinstance(want, dict) and isinstance(got, dict):
        out = [f"{where}: keys {sorted(set(got) ^ set(want))}"] if set(got) != set(want) else []
        return out + [d for k in want if k in got for d in _differences(got[k], want[k], f"{where}.{k}")]
    if isinstance(want, list) and isinstance(got, list):
        if len(got) != len(want):
            return [f"{where}: {len(got)} items, not {len(want)}"]
        return [
            d
            for i, (g, w) in enumerate(zip(got, want, strict=True))
            for d in _differences(g, w, f"{where}[{i}]")
        ]
    if isinstance(want, float) and isinstance(got, float):
        rel = FLOAT32_FIGURE_REL if ".lod_error." in where else FIGURE_REL
        return [] if abs(got - want) <= rel * abs(want) else [f"{where}: {got!r}, not {want!r}"]
    return [] if (type(got), got) == (type(want), want) else [f"{where}: {got!r}, not {want!r}"]


def test_a_bake_without_lods_is_byte_identical_to_the_bake_before_lods(tmp_path, request):
    """tests/golden/bake_without_lods.json holds what bonevat wrote for CesiumMan before mesh LODs
    existed (main at 1b19074): the SHA-256 of the GLB and EXR and the whole bonevat.json (source
    paths as file names). A bake without --lods must write the same GLB and EXR bytes and the same
    bonevat.json (on the machine the golden was made on, byte for byte; elsewhere its figures
    within FIGURE_REL, the float32-measured influence-LOD figures within FLOAT32_FIGURE_REL).
    A change that alters every bake on purpose regenerates the golden with
    ``pytest --regen-golden``."""
    out = tmp_path / "out"
    assert main(["bake", str(asset("CesiumMan")), "-o", str(out)]) == 0
    meta = json.loads((out / "bonevat.json").read_text())
    for rec in [meta["source"], *meta["sources"]]:
        rec["path"] = rec["file"]
    sha = {n: hashlib.sha256((out / n).read_bytes()).hexdigest() for n in ("CesiumMan.glb", "CesiumMan.exr")}
    golden = json.loads(GOLDEN.read_text())
    if request.config.getoption("--regen-golden"):
        about = (
            "bonevat bake tests/assets/CesiumMan.glb -o OUT (no --lods), regenerated by pytest --regen-golden"
        )
        golden.update({"about": about, "sha256": sha, "bonevat.json": meta})
        GOLDEN.write_text(json.dumps(golden, indent=1) + "\n")
    assert sha == golden["sha256"]
    assert _differences(meta, golden["bonevat.json"]) == []
    assert sorted(p.name for p in out.glob("*.glb")) == ["CesiumMan.glb"]


def test_write_bake_of_a_result_without_lods_adds_no_lod_file_or_key(tmp_path, cesium_result):
    """The API path: a BakeResult without levels writes no LOD file and no LOD key."""
    out = write_bake(cesium_result, tmp_path / "api")
    meta = json.loads((out / "bonevat.json").read_text())
    assert "mesh_lods" not in meta and "lods" not in meta["meshes"]["items"][0]
    assert not list(out.glob("*_LOD*.glb"))


# --- authored LODs -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, want",
    [
        ("Body", ("Body", 0)),
        ("Body_LOD1", ("Body", 1)),
        ("Body_lod2", ("Body", 2)),
        ("Body_LOD_3", ("Body", 3)),
        ("Body.LOD1", ("Body", 1)),
        ("Body-LOD1", ("Body", 1)),
        ("LOD1_Body", ("Body", 1)),
        ("LOD_2_Body", ("Body", 2)),
        ("lod1_Body", ("Body", 1)),
        ("Body_LOD0", ("Body", 0)),
        ("BodyLOD1", ("BodyLOD1", 0)),  # no separator: not a marker
        ("LODGE_roof", ("LODGE_roof", 0)),
        ("Body_LOD", ("Body_LOD", 0)),
    ],
)
def test_lod_names(name, want):
    assert lod_name(name) == want


def _grid_primitive(b, rows: int, cols: int, height: float, extra_joint: int | None = None) -> dict:
    """A cols × rows grid in the x–y plane over y ∈ [0, height], each vertex weighted between the
    chain joints below and above it (weights linear in y). Rows of a coarser grid (rows − 1 dividing
    the finer one's) are rows of the finer one: the same positions and weights."""
    y = np.linspace(0.0, height, rows)
    x = np.linspace(-0.2, 0.2, cols)
    xx, yy = np.meshgrid(x, y)
    pos = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], 1)
    lower = np.minimum(np.floor(pos[:, 1]), 1).astype(int)
    frac = np.clip(pos[:, 1] - lower, 0, 1)
    joints = np.zeros((len(pos), 4), int)
    weights = np.zeros((len(pos), 4))
    joints[:, 0], joints[:, 1] = lower, lower + 1
    weights[:, 0], weights[:, 1] = 1 - frac, frac
    if extra_joint is not None:
        joints[:, 2] = extra_joint
        weights[:, :3] = [0.45, 0.45, 0.1]
    tris = []
    for r in range(rows - 1):
        for c in range(cols - 1):
            a = r * cols + c
            tris += [a, a + 1, a + cols, a + 1, a + cols + 1, a + cols]
    return {
        "attributes": {
            "POSITION": b.accessor(pos, bounds=True),
            "JOINTS_0": b.accessor(joints, np.uint16),
            "WEIGHTS_0": b.accessor(weights),
        },
        "indices": b.accessor(np.array(tris), np.uint32),
    }


def authored_rig(tmp_path, lods, how="names", skin_of_lod=0):
    """A 3-joint chain bending about z with a grid 'Body' (17 rows) skinned to it, and authored
    LODs with ``lods`` rows each, named ``Body_LOD<k>`` (how="names") or listed by the body's
    MSFT_lod outside the scene (how="msft"). skin_of_lod : 0 (the body's), 1 (a second skin of the
    same joints), 2 (a skin with a joint the body's does not have), None (no skin, below no joint)."""
    from rigs import axis_angle

    from bonevat.io.gltf_builder import GltfBuilder

    b = GltfBuilder()
    joints = [b.node("j0"), None, None]
    joints[1] = b.node("j1", joints[0], translation=[0, 1, 0])
    joints[2] = b.node("j2", joints[1], translation=[0, 1, 0])
    spare = b.node("spare", joints[0], translation=[1, 0, 0])
    body = b.node("Body", mesh=b.mesh("Body", [_grid_primitive(b, 17, 5, 2.0)]), skin=0)
    bind = np.repeat(np.eye(4)[None], 4, 0)
    bind[1, 1, 3], bind[2, 1, 3], bind[3, 0, 3] = 1, 2, 1
    b.skin(joints, np.linalg.inv(bind[:3]))
    if skin_of_lod == 1:
        b.skin(joints, np.linalg.inv(bind[:3]), name="again")
    if skin_of_lod == 2:
        b.skin([*joints, spare], np.linalg.inv(bind), name="wider")
    lod_nodes = []
    for k, rows in enumerate(lods, 1):
        prim = _grid_primitive(b, rows, 3, 2.0, extra_joint=3 if skin_of_lod == 2 else None)
        name = f"Body_LOD{k}" if how == "names" else f"Body low {k}"
        skin = {} if skin_of_lod is None else {"skin": min(skin_of_lod, 1)}
        node = b.node(name, mesh=b.mesh(name, [prim]), **skin)
        lod_nodes.append(node)
    if how == "msft":
        b.doc["nodes"][body]["extensions"] = {"MSFT_lod": {"ids": lod_nodes}}
        b.doc["extensionsUsed"] = ["MSFT_lod"]
        for n in lod_nodes:  # outside the scene, as the extension intends
            b.doc["scenes"][0]["nodes"].remove(n)
    t = np.array([0.0, 1.0])
    b.animation("bend", [(n, "rotation", "LINEAR", t, axis_angle([0, 0, 1], [0.0, 0.6])) for n in joints])
    path = tmp_path / f"authored_{how}.glb"
    path.write_bytes(b.glb())
    return path


@pytest.mark.parametrize("how", ["names", "msft"])
def test_authored_lods_are_baked_beside_lod0_on_the_one_texture(tmp_path, capsys, how):
    """Body (17 rows × 5 columns) with authored LODs of 9 and 5 rows × 3 columns: every row and
    column of a LOD lies on the body's grid with the body's weights, so each LOD vertex must decode
    and skin exactly as the body's vertex at the same position (the same encoded data: tolerance 0),
    at every time. The LOD GLBs hold one item named as LOD 0's; no LOD mesh is in LOD 0."""
    src = authored_rig(tmp_path, [9, 5], how)
    out = tmp_path / "out"
    assert main(["bake", str(src), "-o", str(out)]) == 0
    meta = json.loads((out / "bonevat.json").read_text())
    assert [(lv["level"], lv["requested"], lv["source"]) for lv in meta["mesh_lods"]["levels"]] == [
        (1, None, "authored"),
        (2, None, "authored"),
    ]
    (item,) = meta["meshes"]["items"]
    assert item["name"] == "Body" and item["vertices"] == 17 * 5
    assert [(e["vertices"], e["triangles"]) for e in item["lods"]] == [(9 * 3, 8 * 2 * 2), (5 * 3, 4 * 2 * 2)]
    assert [e["reached"] for e in item["lods"]] == [32 / 128, 16 / 128]
    files = read_bake(out)
    (body,) = files.meshes[0][1]
    where = {tuple(p): i for i, p in enumerate(body.positions.tolist())}
    for level in (1, 2):
        lod = lod_files(files, level)
        assert [n for n, _ in lod.meshes] == ["Body"]
        (prim,) = lod.meshes[0][1]
        source = np.array([where[tuple(p)] for p in prim.positions.tolist()])
        for t in (0.0, 0.4, 0.9):
            np.testing.assert_array_equal(evaluate(lod, 0, t)[0], evaluate(files, 0, t)[0][source])
    # verify rebuilds the source's LOD 0 (the LODs taken out as the bake took them) and passes
    assert main(["verify", str(out)]) == 0
    capsys.readouterr()
    assert main(["inspect", str(src)]) == 0
    text = capsys.readouterr().out
    assert (
        "meshes: 1, 85 vertices" in text
        and f"mesh LODs: 2 authored ({'MSFT_lod' if how == 'msft' else 'names'})" in text
    )


@pytest.mark.parametrize(
    "kwargs, says",
    [
        (
            {"skin_of_lod": 2},
            "authored LOD1 'Body_LOD1' is bound to bones the skeleton does not have: 'spare'",
        ),
        (
            {"skin_of_lod": 1},
            "authored LOD1 'Body_LOD1' has another skin (skin 1) than its LOD 0 'Body' (skin 0)",
        ),
        (
            {"skin_of_lod": None},
            "authored LOD 'Body_LOD1' is not bound to the skeleton (neither skinned nor below a joint)",
        ),
        ({"skin_of_lod": None, "how": "msft"}, "authored LOD 'Body low 1' is not bound to the skeleton"),
    ],
)
def test_an_authored_lod_bound_otherwise_is_one_line_exit_2(tmp_path, capsys, kwargs, says):
    src = authored_rig(tmp_path, [9], **kwargs)
    out = tmp_path / "out"
    assert main(["bake", str(src), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err, err
    assert not out.exists()


def test_authored_lods_and_lods_together_are_refused(tmp_path, capsys):
    src = authored_rig(tmp_path, [9])
    assert main(["bake", str(src), "-o", str(tmp_path / "out"), "--lods", "0.5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds authored mesh LODs (names); --lods would replace them" in err


def test_the_bakes_own_shader_skins_the_lod_glbs_with_the_one_texture_on_lavapipe(cesium):
    """A real consumer: the bake's WGSL kernel (bonevat.shaders.compute; its GLSL and HLSL twins
    are held to it in test_shaders), run by wgpu on lavapipe, skins every LOD GLB's vertices (all
    levels in one dispatch) with the bake's one texture, and agrees with bonevat.decode on each LOD
    within test_shaders' POSITION_REL (float32 arithmetic in another order: a few ulps of the
    largest coordinate)."""
    from test_shaders import POSITION_REL, WORKGROUP, _compile, _gpu, _inputs

    from bonevat.gpu.compute import run_compute

    _gpu()
    files = read_bake(cesium)
    meta = files.meta
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    diag = meta["meshes"]["items"][0]["diagonal"]
    t = 0.37 * meta["clips"][0]["duration"]
    lods = [lod_files(files, level) for level in range(1, len(FRACTIONS) + 1)]
    per_level = [_inputs(lod) for lod in lods]
    inputs = [np.concatenate(cols) for cols in zip(*per_level, strict=True)]
    count = len(inputs[0])
    pos, _, _ = run_compute(
        _compile("wgsl", meta, True),
        "main",
        storage_in=inputs,
        storage_out=[((count, 4), np.float32)] * 3,
        uniform=np.array([t, 0, 1.0, count], np.float32).tobytes(),
        texture=image,
        workgroups=-(-count // WORKGROUP),
    )
    want = np.concatenate([evaluate(lod, 0, t)[0] for lod in lods])
    rel = np.linalg.norm(pos[:, :3] - want, axis=1) / diag
    assert count == sum(len(lod.meshes[0][1][0].positions) for lod in lods)
    assert rel.max() <= POSITION_REL, rel.max()


def test_a_batch_manifest_takes_lods_and_reports_bad_ones(tmp_path):
    from bonevat.batch import read_manifest, run_item

    manifest = tmp_path / "bake.toml"
    manifest.write_text(
        f'[[skeleton]]\nname = "good"\nsources = ["{asset("RiggedSimple")}"]\nlods = [0.5]\n'
        f'[[skeleton]]\nname = "bad"\nsources = ["{asset("RiggedSimple")}"]\nlods = [0.5, 0.7]\n'
    )
    good, bad = read_manifest(manifest)
    assert run_item(good).status == "baked"
    meta = json.loads((Path(good.output) / "bonevat.json").read_text())
    assert [lv["file"] for lv in meta["mesh_lods"]["levels"]] == ["good_LOD1.glb"]
    assert (Path(good.output) / "good_LOD1.glb").exists()
    outcome = run_item(bad)
    assert outcome.status == "failed" and "LOD2 (0.7) is not below LOD1 (0.5)" in outcome.message
    assert not Path(bad.output).exists()


@pytest.mark.parametrize(
    "extension, says",
    [
        ({"ids": [99]}, "MSFT_lod ids [99] are not node indices"),
        ({"ids": "1"}, "MSFT_lod ids 1 are not node indices"),
        ({"ids": [5, 5]}, "MSFT_lod ids [5, 5] repeat a node"),
        ([1], "MSFT_lod ids None are not node indices"),
    ],
)
def test_a_malformed_msft_lod_is_one_line_exit_2(tmp_path, capsys, extension, says):
    src = authored_rig(tmp_path, [9], "msft")
    doc, blob, _ = load_document(src)
    body = next(i for i, n in enumerate(doc["nodes"]) if n.get("name") == "Body")
    doc["nodes"][body]["extensions"] = {"MSFT_lod": extension}
    bad = tmp_path / "bad.gltf"
    (tmp_path / "bad.bin").write_bytes(blob)
    doc["buffers"][0]["uri"] = "bad.bin"
    bad.write_text(json.dumps(doc))
    assert main(["bake", str(bad), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err, err
