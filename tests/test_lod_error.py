"""The mesh LODs' measured error (bonevat.lod.error, bonevat.lod.switch) and verify's check of it
(bonevat.verify_lods): exact surface distances on cases with a known answer, both directions of
the measure, the switch-distance formula, and broken LOD files planted into a real bake."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pygltflib
import pytest
from conftest import asset

from bonevat.bake import BakeOptions, bake
from bonevat.io.bake_reader import read_bake
from bonevat.lod.error import Surface, point_triangle_distance, surface_error, surface_samples
from bonevat.lod.switch import projection_scale, switch_rows
from bonevat.output import write_bake
from bonevat.tolerances import FLOAT_EPS
from bonevat.verify import verify
from bonevat.verify_lods import LOD_AGREEMENT, lod_report

#: float64 round-off of a distance computed from coordinates of magnitude ≤ 4: a few ulps of 4
F64 = 1e-13


def _grid(n: int, x0: float = 0.0, size: float = 1.0):
    """An n × n vertex grid of the square [x0, x0 + size] × [0, size] in the plane z = 0."""
    x, y = np.meshgrid(np.linspace(x0, x0 + size, n), np.linspace(0, size, n))
    v = np.column_stack([x.ravel(), y.ravel(), np.zeros(n * n)])
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    return v, np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])


# --- the distance: known answers -------------------------------------------------------------------


def test_a_plane_offset_by_h_is_h_away():
    """Points h above (and below) a triangulated unit square, inside its outline, are h from it:
    float64 arithmetic on unit coordinates, exact to a few ulps."""
    v, t = _grid(21)
    rng = np.random.default_rng(1)
    for h in (1e-4, 0.03, 0.7):
        p = np.column_stack([rng.uniform(0, 1, (500, 2)), np.where(rng.random(500) < 0.5, h, -h)])
        np.testing.assert_allclose(Surface(v, t).distance(p), h, rtol=0, atol=F64)


def test_a_point_beside_a_triangle_is_as_far_as_its_edge_or_vertex():
    """Over the edge y = 0 of the triangle (0,0,0) (1,0,0) (0,1,0): (0.5, −0.3, 0.4) is 0.5 from
    the edge's point (0.5, 0, 0); beyond the corner, (−0.3, −0.4, 0) is 0.5 from (0, 0, 0); over the
    hypotenuse, (1, 1, 0) is √2 / 2 from (0.5, 0.5, 0); inside, (0.2, 0.2, −0.25) is 0.25 from the
    plane. The numpy specification and the grid search (numba) agree on each."""
    a, b, c = np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]])
    points = np.array([[0.5, -0.3, 0.4], [-0.3, -0.4, 0.0], [1.0, 1.0, 0.0], [0.2, 0.2, -0.25]])
    want = [0.5, 0.5, math.sqrt(0.5), 0.25]
    n = len(points)
    spec = point_triangle_distance(points, *(np.repeat(x, n, 0) for x in (a, b, c)))
    np.testing.assert_allclose(spec, want, rtol=0, atol=F64)
    grid = Surface(np.concatenate([a, b, c]), np.array([[0, 1, 2]])).distance(points)
    np.testing.assert_allclose(grid, want, rtol=0, atol=F64)


@pytest.mark.parametrize("thread_points", [4096, 16])
def test_the_grid_search_finds_the_nearest_of_every_triangle(monkeypatch, thread_points):
    """Against the brute force minimum over every triangle (the numpy specification), on a soup of
    large and small random triangles and points inside and far outside their box: the grid's stop
    rule never misses a nearer triangle (equal to float64 round-off), in one thread or split among
    several (16 points each)."""
    import bonevat.lod.error as error

    monkeypatch.setattr(error, "THREAD_POINTS", thread_points)
    rng = np.random.default_rng(3)
    v = np.concatenate([rng.normal(size=(300, 3)), rng.normal(size=(30, 3)) * 4])
    t = np.concatenate([rng.integers(0, 300, (600, 3)), rng.integers(0, 330, (20, 3))])
    p = np.concatenate([rng.normal(size=(200, 3)), rng.normal(size=(50, 3)) * 20])
    brute = np.array(
        [
            point_triangle_distance(np.repeat(q[None], len(t), 0), v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]).min()
            for q in p
        ]
    )
    np.testing.assert_allclose(Surface(v, t).distance(p), brute, rtol=1e-12, atol=0)


def test_a_dropped_part_is_caught_from_lod0_and_only_from_lod0():
    """LOD 0: two unit squares 3 apart in one plane; LOD k: the first alone. Every point of LOD k lies
    on LOD 0 (distance 0 one way), but the farthest vertex of the dropped square, at x = 4, is 3 from
    the kept one, whose nearest points are on its edge x = 1: the figure is 3."""
    v1, t1 = _grid(5)
    v2, t2 = _grid(5, x0=3.0)
    ref = np.concatenate([v1, v2])[None]
    ref_t = np.concatenate([t1, t2 + len(v1)])
    worst = surface_error(ref, ref_t, v1[None], t1)
    samples = len(surface_samples(t1, len(v1))[0])
    assert np.max(worst[:samples]) <= F64  # LOD k to LOD 0: nothing to see
    lod0_side = worst[samples:]
    np.testing.assert_allclose(lod0_side[len(v1) :].max(), 3.0, rtol=0, atol=F64)
    assert lod0_side[: len(v1)].max() <= F64


def test_the_measured_frames_are_a_stated_subset_of_each_clip():
    """FRAMES_PER_CLIP frames of each clip, spaced evenly from its first to its last (rounded to the
    nearest sampled frame); a clip with fewer frames gives all of them."""
    from bonevat.decode import ClipRows
    from bonevat.lod.error import FRAMES_PER_CLIP, measured_frames

    clips = [
        ClipRows(1, 145, 30.0, 4.8, 4.8),
        ClipRows(146, 1, 0.0, 0.0, 0.0),
        ClipRows(147, 4, 30.0, 0.1, 0.1),
    ]
    got = measured_frames(clips)
    assert FRAMES_PER_CLIP == 6
    assert got == [
        (0, 0),
        (0, 29),
        (0, 58),
        (0, 86),
        (0, 115),
        (0, 144),
        (1, 0),
        (2, 0),
        (2, 1),
        (2, 2),
        (2, 3),
    ]


# --- the switch distance ---------------------------------------------------------------------------


def test_the_switch_distance_is_docs_formula_and_rescales():
    """d = error × diagonal × P / B, P = (H / 2) / tan(fov / 2): docs/shaders.md's Soldier example
    (2.4e-2 × 0.247 × 935 ≈ 5.6 units at 1080 px, 60°, 1 px). The largest absolute error of the items
    sets the distance, the largest relative one the row's error; the rescaling the contract gives
    reproduces another screen's distance."""
    assert projection_scale(1080, 60) == pytest.approx(540 / math.tan(math.radians(30)), rel=1e-15)
    one = {4: {"max": 2.4e-2, "p99": 1e-2}, 2: {"max": 3e-2, "p99": 2e-2}, 1: {"max": 4e-2, "p99": 3e-2}}
    two = {m: {"max": e["max"] * 2, "p99": e["p99"]} for m, e in one.items()}
    rows = switch_rows([[one], [two]], [0.247, 0.05])["rows"]
    row = next(r for r in rows if r["influences"] == 4)
    assert row["distance"] == pytest.approx(2.4e-2 * 0.247 * 935.3, rel=1e-4)
    assert row["error"] == pytest.approx(4.8e-2)  # the small item's relative error
    other = switch_rows([[one], [two]], [0.247, 0.05], resolution=720, fov_degrees=90, pixels=2)["rows"][0]
    scale = (720 / 1080) * (math.tan(math.radians(30)) / math.tan(math.radians(45))) * (1 / 2)
    assert other["distance"] == pytest.approx(row["distance"] * scale, rel=1e-12)


# --- a real bake: CesiumMan with one generated LOD -------------------------------------------------


@pytest.fixture(scope="module")
def cesium_lod(tmp_path_factory):
    """CesiumMan baked with --lods 0.5: (result, folder)."""
    result = bake(asset("CesiumMan"), BakeOptions(lods=(0.5,)))
    return result, write_bake(result, tmp_path_factory.mktemp("lod_error") / "cesium")


def test_the_bake_records_the_table_and_the_schema_holds_it(cesium_lod):
    """bonevat.json holds items[].lods[].error and mesh_lods.switch (validated against the
    published schema), LOD 0 with 4 influences is the reference itself (0), and each row's
    distance is its error's by the formula."""
    jsonschema = pytest.importorskip("jsonschema")
    from bonevat.io.metadata import schema_document

    _, folder = cesium_lod
    meta = json.loads((folder / "bonevat.json").read_text())
    jsonschema.validate(meta, schema_document())
    item = meta["meshes"]["items"][0]
    assert set(item["lods"][0]["error"]) == {"max", "p99"}
    rows = {(r["level"], r["influences"]): r for r in meta["mesh_lods"]["switch"]["rows"]}
    assert set(rows) == {(k, m) for k in (0, 1) for m in (4, 2, 1)}
    assert rows[0, 4]["error"] == 0.0
    assert rows[1, 4]["error"] == item["lods"][0]["error"]["max"] > 0
    p = projection_scale(1080, 60)
    for r in rows.values():
        assert r["distance"] == pytest.approx(r["error"] * item["diagonal"] * p, rel=1e-12)


def test_the_influence_rows_stay_within_the_influence_lod_figures(cesium_lod):
    """LOD 0 with m influences against LOD 0 with 4: every sample is a convex combination of vertices
    (a vertex, a centroid, a midpoint), and the same combination of the 4-influence vertices lies on
    the reference surface, so its distance is at most the vertices' largest displacement |v_m − v_4|.
    That is at most lod_error[m] + lod_error[4] (each against the rig, relative, over every sampled
    frame, a superset of the measured ones) plus twice the texture's precision drift (those figures
    skin the unrounded texels; this measure the stored ones) and the float32 decode (a hundred ulps
    of the diagonal, LOD_AGREEMENT). The bound is not attained: vertices slide along the surface."""
    _, folder = cesium_lod
    meta = json.loads((folder / "bonevat.json").read_text())
    item = meta["meshes"]["items"][0]
    drift = 2 * meta["accuracy"]["texture_drift"] / item["diagonal"]
    rows = {(r["level"], r["influences"]): r["error"] for r in meta["mesh_lods"]["switch"]["rows"]}
    for m in (2, 1):
        bound = item["lod_error"][str(m)]["max"] + item["lod_error"]["4"]["max"] + drift + LOD_AGREEMENT
        assert 0 < rows[0, m] <= bound


def _plant(folder, tmp_path, change) -> object:
    """A copy of the bake in ``folder`` whose LOD 1 GLB has ``change(attributes, arrays)`` applied to
    its first primitive's POSITION / COLOR_0 arrays (tightly packed, rewritten in place)."""
    out = tmp_path / "planted"
    shutil.copytree(folder, out)
    path = next(out.glob("*_LOD1.glb"))
    g = pygltflib.GLTF2().load(str(path))
    blob = bytearray(g.binary_blob())
    prim = g.meshes[g.nodes[next(i for i, n in enumerate(g.nodes) if n.mesh is not None)].mesh].primitives[0]
    arrays = {}
    for name, dtype, width in (("POSITION", np.float32, 3), ("COLOR_0", None, 4)):
        acc = g.accessors[getattr(prim.attributes, name)]
        view = g.bufferViews[acc.bufferView]
        dt = np.dtype(dtype or {5121: np.uint8, 5123: np.uint16}[acc.componentType])
        assert view.byteStride in (None, dt.itemsize * width)
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        arrays[name] = (start, np.frombuffer(blob, dt, acc.count * width, start).reshape(-1, width).copy())
    change({k: v for k, (_, v) in arrays.items()})
    for start, a in arrays.values():
        blob[start : start + a.nbytes] = a.tobytes()
    g.set_binary_blob(bytes(blob))
    g.save(str(path))
    return out


@pytest.fixture(scope="module")
def unbroken(cesium_lod):
    """verify's report of the bake as written (sampled frames only)."""
    return verify(cesium_lod[1], midpoints=False)


def test_an_unbroken_lod_passes_verify(cesium_lod, unbroken):
    """The files as baked: verify measures the same table (the same bytes through the same float32
    decoder: within LOD_AGREEMENT) and passes."""
    _, folder = cesium_lod
    report = unbroken
    assert report.mesh_lods["pass"] and report.mesh_lods["problems"] == []
    assert report.passed
    meta = json.loads((folder / "bonevat.json").read_text())
    for mine, rec in zip(
        report.mesh_lods["switch"]["rows"], meta["mesh_lods"]["switch"]["rows"], strict=True
    ):
        assert abs(mine["error"] - rec["error"]) <= LOD_AGREEMENT


def test_a_moved_vertex_in_a_lod_fails_verify_naming_it(cesium_lod, tmp_path):
    """One LOD-1 vertex moved by a tenth of the diagonal off the body (+z, the side it faces): the
    LOD's max error grows past the recorded one (itself about 1e-2) and verify fails, the problem
    naming the mesh, the level and the figure measured against the one recorded. The figure is the
    tenth: the vertex was LOD 0's farthest along +z, so its nearest LOD-0 point is where it was,
    and CesiumMan's bones are rigid (transform fit 2e-7), keeping the offset's length; float32
    decoding of coordinates of the diagonal's size adds ~1e-7 of it, well inside rel 1e-3."""
    _, folder = cesium_lod
    diag = json.loads((folder / "bonevat.json").read_text())["meshes"]["items"][0]["diagonal"]

    def move(a):
        pos = a["POSITION"]
        v = int(np.argmax(pos[:, 2]))  # the vertex farthest along +z: nothing of the body beyond it
        pos[v, 2] += np.float32(0.1 * diag)

    report = verify(_plant(folder, tmp_path, move), midpoints=False)
    assert not report.passed and not report.mesh_lods["pass"]
    line = next(p for p in report.mesh_lods["problems"] if "LOD 1 with 4 influences: max" in p)
    from bonevat.verify import report_text

    assert "broken LOD: " + line in report_text(report)
    assert report_text(report).endswith("mesh LODs broken (above)")
    assert "mesh 'Cesium_Man'" in line and "CesiumMan_LOD1.glb" in line
    got = report.mesh_lods["items"][0]["lods"][0]["error"]["max"]
    assert got > report.mesh_lods["items"][0]["lods"][0]["recorded"]["max"] + LOD_AGREEMENT
    assert got == pytest.approx(0.1, rel=1e-3)


def test_a_vertex_bound_to_a_wrong_bone_fails_verify(cesium_lod, tmp_path):
    """One LOD-1 vertex held by one bone (weight 255/255) rebound to another bone far along the
    skeleton: at rest it sits where it did, but the walk moves it with the wrong bone, and the
    measured error passes the recorded one by far more than LOD_AGREEMENT (FLOAT_EPS-sized)."""
    _, folder = cesium_lod
    meta = json.loads((folder / "bonevat.json").read_text())
    assert meta["meshes"]["influences"]["layout"] == "compact7"  # i0 in the alpha byte's low 7 bits
    names = [b["name"] for b in meta["bones"]]

    def rebind(a):
        color = a["COLOR_0"]
        rigid = np.flatnonzero(color[:, 0] == 255)
        legs = [v for v in rigid if "leg" in names[color[v, 3] & 127]]
        v = legs[0]
        head = next(i for i, n in enumerate(names) if "neck" in n or "head" in n)
        color[v, 3] = (color[v, 3] & 128) | head

    files = read_bake(_plant(folder, tmp_path, rebind))
    section = lod_report(files)
    assert not section["pass"]
    assert any("LOD 1 with 4 influences: max" in p for p in section["problems"])
    got = section["items"][0]["lods"][0]
    assert got["error"]["max"] > got["recorded"]["max"] + 100 * FLOAT_EPS


def test_the_bake_report_and_verify_print_the_table(cesium_lod, unbroken):
    """The bake's terminal summary and verify's (text, and the HTML report's section) show the mesh
    LOD × influences table with the recorded LOD-1 figure and its switch distance."""
    from bonevat.report import bake_summary
    from bonevat.verify import report_text
    from bonevat.verify_report import _mesh_lods_html

    result, folder = cesium_lod
    row = next(r for r in result.mesh_lod_switch["rows"] if (r["level"], r["influences"]) == (1, 4))
    cell = f"{row['error']:.2e} @ {row['distance']:.3g}"
    assert "mesh LOD × influences" in bake_summary(result, folder) and cell in bake_summary(result, folder)
    report = unbroken
    assert cell in report_text(report) and "hold for the LOD files" in report_text(report)
    page = _mesh_lods_html(report.mesh_lods)
    assert "<h2>Mesh LODs</h2>" in page and cell in page and "PASS" in page


def test_a_lod_with_a_vertex_off_the_numbers_is_a_problem_not_a_crash(cesium_lod, tmp_path):
    """A LOD-1 position set to NaN: verify names the file and the mesh instead of measuring."""
    _, folder = cesium_lod

    def spoil(a):
        a["POSITION"][0, 0] = np.nan

    section = lod_report(read_bake(_plant(folder, tmp_path, spoil)))
    assert not section["pass"]
    assert section["problems"] == [
        "LOD 1 (CesiumMan_LOD1.glb) mesh 'Cesium_Man': positions that are not finite"
    ]


def _record(folder, section) -> None:
    """Write what ``section`` (lod_report) measured into the bake's bonevat.json, as a bake that
    measured these files itself would: every item's lods[].error and the switch rows."""
    path = folder / "bonevat.json"
    meta = json.loads(path.read_text())
    for item, got in zip(meta["meshes"]["items"], section["items"], strict=True):
        for entry, row in zip(item["lods"], got["lods"], strict=True):
            entry["error"] = row["error"]
    meta["mesh_lods"]["switch"] = section["switch"]
    path.write_text(json.dumps(meta))


def test_a_switch_distance_short_of_its_error_fails_verify(cesium_lod, tmp_path):
    """The recorded errors as baked, LOD 1 × 4's switch distance halved in bonevat.json: the files'
    error is what the bake recorded (no agreement check fires), but at the halved distance it covers
    twice the recorded pixel budget, beyond the row's ceiling (distance × pixels / P scene units);
    the line says so with both distances. Halving is ~1e4 times the measures' float32 slack."""
    _, folder = cesium_lod
    out = tmp_path / "short"
    shutil.copytree(folder, out)
    meta = json.loads((out / "bonevat.json").read_text())
    row = next(r for r in meta["mesh_lods"]["switch"]["rows"] if (r["level"], r["influences"]) == (1, 4))
    need = row["distance"]
    row["distance"] /= 2
    (out / "bonevat.json").write_text(json.dumps(meta))
    section = lod_report(read_bake(out))
    assert not section["pass"]
    assert len(section["problems"]) == 1, section["problems"]
    line = section["problems"][0]
    assert line.startswith("LOD 1 with 4 influences: the files' error") and f"need {need:.3g})" in line


def test_a_lod_as_far_off_as_the_character_fails_verify_even_when_recorded(cesium_lod, tmp_path):
    """One LOD-1 vertex moved two diagonals away, and bonevat.json rewritten with the figures measured
    from that file (as a bake that simplified badly and measured itself would record them): every
    recorded-against-measured check passes, but LOD 1's error is past the mesh's own diagonal, the
    table's absolute ceiling, and verify fails on it (for 4, 2 and 1 influences: the vertex is off
    whatever skins it)."""
    _, folder = cesium_lod
    diag = json.loads((folder / "bonevat.json").read_text())["meshes"]["items"][0]["diagonal"]

    def fling(a):
        a["POSITION"][0, 2] += np.float32(2 * diag)

    out = _plant(folder, tmp_path, fling)
    _record(out, lod_report(read_bake(out)))
    section = lod_report(read_bake(out))
    assert not section["pass"]
    assert [p.split(":")[0] for p in section["problems"]] == [
        f"LOD 1 with {m}" for m in ("4 influences", "2 influences", "1 influence")
    ]
    assert all("as large as the largest mesh's diagonal" in p for p in section["problems"])
