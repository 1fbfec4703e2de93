"""The Godot profile on Godot's own loaders: the import simulated step by step as Godot's current
source does it (tests/engine_import/godot.py cites each step), the emitted .gdshader run on
lavapipe on that data, and the result compared with the decoder by vertex correspondence (Godot
reorders vertices on import), within the shaders' 1e-5 of the diagonal.

Half bakes are exact on Godot's EXR loader because the encoder writes no half subnormals
(bonevat.encode.halfs): the loader would flush them to zero. Normals pass through Godot's 16-bit
octahedral storage on every surface, which costs up to ``godot.OCTAHEDRAL_BOUND``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import asset
from engine_import import godot
from test_engines import SPEED, _compile, _largest, _run
from test_shaders import NORMAL_ABS, POSITION_REL, _gpu

from bonevat.bake import BakeOptions, bake
from bonevat.decode import evaluate
from bonevat.encode.halfs import HALF_MIN_NORMAL, subnormal_count, to_half
from bonevat.engines.godot import SPEED_REL_BOUND, START_BOUND, playback_color
from bonevat.io.bake_reader import EncodedVertices, read_bake
from bonevat.output import write_bake

MODES = ("lbs", "matrix", "dqs")
PRECISIONS = ("half", "float")
#: a half texel component moves by at most this when the encoder rounds it out of the subnormals
FLUSH_STEP = 2.0**-15
HALF_DQS = BakeOptions(mode="dqs", precision="half")


@pytest.fixture(scope="module")
def bakes(tmp_path_factory):
    """{(mode, precision): folder} of CesiumMan."""
    root = tmp_path_factory.mktemp("godot-bakes")
    out = {}
    for m in MODES:
        for p in PRECISIONS:
            out[m, p] = write_bake(
                bake(asset("CesiumMan"), BakeOptions(mode=m, precision=p)), root / f"{m}-{p}"
            )
    return out


def _diagonals(files) -> np.ndarray:
    return np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in files.meta["meshes"]["items"]])


def _cases(files):
    """Every clip at its start, inside, and past the end looping and clamped."""
    for ci, clip in enumerate(files.meta["clips"]):
        d = clip["duration"]
        for t, loop in ((0.0, True), (0.37 * d, True), (1.3 * d + 0.01, True), (1.3 * d + 0.01, False)):
            yield ci, t, loop


def _worst_godot(files, code, imported, normals_from=None, lod=None) -> tuple[float, float]:
    """Largest position error (relative to each mesh's diagonal) and normal error of Godot's
    vertices against the decoder, each Godot vertex compared with the bake vertex it holds
    (``imported.source``), not by index. normals_from: the bake whose normals the decoder skins (by
    default ``files``). lod: (G,) the vertex a LOD's indices draw in place of each vertex."""
    diag = _diagonals(files)[imported.source]
    ref = normals_from or files
    worst_p = worst_n = 0.0
    for ci, t, loop in _cases(files):
        got = _run(code, imported, ci, t, loop, 3)
        pos, nrm = got[0][:, :3], got[1][:, :3]
        if lod is not None:
            pos, nrm = pos[lod], nrm[lod]
        want_p, _ = evaluate(files, ci, t, loop=loop)
        _, want_n = evaluate(ref, ci, t, loop=loop, normals=True)
        want_p, want_n = want_p[imported.source], want_n[imported.source]
        worst_p = max(worst_p, _largest(np.linalg.norm(pos - want_p, axis=1) / diag))
        has = np.linalg.norm(want_n, axis=1) > 0.5
        if np.all(np.isfinite(nrm[has])):
            worst_n = max(worst_n, _largest(np.abs(nrm[has] - want_n[has])))
        else:
            worst_n = float("nan")
    return worst_p, worst_n


def _with_normals(files, imported):
    """``files`` with every primitive's normals replaced by the ones Godot's shader reads."""
    nrm = imported.in_source_order().normal
    meshes, first = [], 0
    for name, prims in files.meshes:
        out = []
        for p in prims:
            n = len(p.positions)
            out.append(dataclasses.replace(p, normals=nrm[first : first + n]))
            first += n
        meshes.append((name, out))
    return dataclasses.replace(files, meshes=meshes)


# --- the encoder: no half subnormals ---------------------------------------------------------


def test_half_texels_round_out_of_the_subnormals_to_the_nearer_neighbour():
    """Every value below 2**-14 in magnitude becomes 0 or ±2**-14, whichever is nearer (within
    2**-15); every other value is float16's own rounding."""
    rng = np.random.default_rng(3)
    tiny = rng.uniform(-HALF_MIN_NORMAL, HALF_MIN_NORMAL, 4000)
    usual = rng.normal(0.0, 2.0, 4000)
    values = np.concatenate([tiny, usual, [0.5 * HALF_MIN_NORMAL, -0.49 * HALF_MIN_NORMAL, 0.0]])
    got = to_half(values)
    assert subnormal_count(got) == 0
    g = got.astype(np.float64)
    small = np.abs(values) < HALF_MIN_NORMAL
    assert set(np.unique(np.abs(g[small]))) <= {0.0, HALF_MIN_NORMAL}
    assert np.abs(g[small] - values[small]).max() <= FLUSH_STEP
    nearer = np.where(np.abs(values[small]) >= 0.5 * HALF_MIN_NORMAL, HALF_MIN_NORMAL, 0.0)
    assert np.array_equal(np.abs(g[small]), nearer)
    assert np.array_equal(got[~small], values[~small].astype(np.float16))


@pytest.mark.parametrize("mode", MODES)
def test_half_bakes_hold_no_subnormal_and_their_drift_figures_measure_the_rounding(
    tmp_path, mode, monkeypatch
):
    """CesiumMan and RiggedSimple baked in half (forced) hold no subnormal texel. The precision
    stage measures the written texture: with the rounding its drift figure moves from what it
    would be without by no more than the rounding can move a vertex (2**-15 per component: at most
    3·√3·2**-15 for a translation and a rotation's three small components, times the largest
    vertex distance, bounded by twice the scene diagonal), and stays within the texture-drift
    budget wherever it was."""
    import bonevat.stages.precision as stage

    for name in ("CesiumMan", "RiggedSimple"):
        new = bake(asset(name), BakeOptions(mode=mode, precision="half"))
        with monkeypatch.context() as m:
            m.setattr(stage, "_round_to", lambda im, p: im.astype(np.float16 if p == "half" else np.float32))
            old = bake(asset(name), BakeOptions(mode=mode, precision="half"))
        assert subnormal_count(new.image) == 0, name
        assert subnormal_count(old.image) > 0, name  # the assets do reach the subnormals
        moved = np.abs(new.image.astype(np.float64) - old.image.astype(np.float64))
        assert moved.max() <= FLUSH_STEP, name
        bound = 3 * np.sqrt(3) * FLUSH_STEP * 2 * max(new.scene_diagonal, 1.0)
        assert abs(new.texture_drift - old.texture_drift) <= bound, name
        budget = new.options.tolerances.texture_drift_rel * new.scene_diagonal
        assert (new.texture_drift <= budget) == (old.texture_drift <= budget), name


def test_default_bakes_of_the_test_assets_hold_no_subnormal(baked_assets):
    """The four shared assets as ``bonevat bake`` writes them (the precision auto chooses): no
    texel of a half texture is a subnormal, and the written EXR says the same."""
    from bonevat.io.exr import read_exr

    halves = 0
    for name, (result, folder) in baked_assets.items():
        if result.precision == "half":
            halves += 1
            assert subnormal_count(result.image) == 0, name
            assert subnormal_count(read_exr(folder / f"{result.name}.exr")) == 0, name
    assert halves, "no default bake is half: this test would check nothing"


# --- the loader: make_half_float --------------------------------------------------------------


def test_godots_exr_loader_keeps_every_normal_half_and_zeroes_the_subnormals():
    """make_half_float on every float16 value read as float32: normal numbers, zeros and
    infinities come back bit for bit, NaN stays NaN, each subnormal becomes +0."""
    bits = np.arange(65536, dtype=np.uint32).astype(np.uint16)
    halves = bits.view(np.float16)
    got = godot.make_half_float(halves.astype(np.float32))
    exp = (bits >> 10) & 0x1F
    sub = (exp == 0) & ((bits & 0x3FF) != 0)
    nan = (exp == 31) & ((bits & 0x3FF) != 0)
    keep = ~sub & ~nan & ~((exp == 0) & (bits & 0x8000 != 0))  # -0 becomes +0 too
    assert np.array_equal(got[keep], bits[keep])
    assert np.all(got[sub] == 0)
    assert np.all(np.isnan(got[nan].view(np.float16)))


def test_without_the_encoders_rounding_godot_moves_a_half_bake(tmp_path, monkeypatch):
    """The pre-fix encoding (float16's own subnormals kept) through Godot's loader: the flushed
    texels move CesiumMan's dqs skin by more than the shaders' bound (measured 3.8e-5; lbs 1.4e-5,
    Soldier dqs 2.0e-3); the bake as written now is within it."""
    _gpu()
    import bonevat.stages.precision as stage

    with monkeypatch.context() as m:
        m.setattr(stage, "_round_to", lambda im, p: im.astype(np.float16 if p == "half" else np.float32))
        old = read_bake(write_bake(bake(asset("CesiumMan"), HALF_DQS), tmp_path / "old"))
    assert subnormal_count(old.texture.image.astype(np.float16)) > 0
    code = _compile("godot", old.folder)
    flushed, _ = _worst_godot(old, code, godot.import_bake(old))
    assert flushed > POSITION_REL, flushed
    new = read_bake(write_bake(bake(asset("CesiumMan"), HALF_DQS), tmp_path / "new"))
    assert _worst_godot(new, code, godot.import_bake(new))[0] <= POSITION_REL


# --- parity -----------------------------------------------------------------------------------


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("mode", MODES)
def test_godot_shader_on_godots_import_matches_the_decoder(bakes, mode, precision):
    """Positions within 1e-5 of the diagonal, compared by correspondence. Normals: Godot's
    octahedral copies lie within OCTAHEDRAL_BOUND of the bake's, and the shader skins them as the
    decoder skins the same copies, within the shaders' normal bound."""
    _gpu()
    files = read_bake(bakes[mode, precision])
    imported = godot.import_bake(files)
    stored = imported.in_source_order().normal
    glb = np.concatenate([p.normals for _, ps in files.meshes for p in ps])
    assert np.linalg.norm(stored - glb, axis=1).max() <= godot.OCTAHEDRAL_BOUND
    code = _compile("godot", bakes[mode, precision])
    pos, nrm = _worst_godot(files, code, imported, normals_from=_with_normals(files, imported))
    assert pos <= POSITION_REL and nrm <= NORMAL_ABS, (pos, nrm)


def test_octahedral_normals_exceed_the_exact_bound_but_keep_the_derived_one(bakes):
    """Against the decoder on the bake's own normals, Godot's skinned normals differ by more than
    float32 rounding (the octahedral step is visible) and by less than the octahedral bound
    widened by the blend's renormalisation (2×: lbs blends rotated normals and normalises; the
    blend of CesiumMan's influences keeps at least half its length) plus the shaders' bound."""
    _gpu()
    files = read_bake(bakes["lbs", "float"])
    _, nrm = _worst_godot(files, _compile("godot", bakes["lbs", "float"]), godot.import_bake(files))
    assert 1e-5 < nrm <= 2 * godot.OCTAHEDRAL_BOUND + NORMAL_ABS, nrm


def test_comparing_by_index_after_godots_reordering_fails(bakes):
    """Godot's vertex order is not the GLB's: the same import compared by index is far off, so a
    probe must match vertices (by attributes, see docs/engines/godot.md) before comparing."""
    _gpu()
    files = read_bake(bakes["lbs", "float"])
    imported = godot.import_bake(files)
    assert not np.array_equal(imported.source, np.arange(len(imported.source)))
    got = _run(_compile("godot", bakes["lbs", "float"]), imported, 0, 0.3, True, 3)[0][:, :3]
    want, _ = evaluate(files, 0, 0.3)
    assert _largest(np.linalg.norm(got - want, axis=1) / _diagonals(files)) > 0.01


def test_matching_by_skin_attributes_recovers_the_correspondence(bakes):
    """The probe's matching (docs/engines/godot.md): each Godot vertex keyed by its position,
    TEXCOORD_1, TEXCOORD_2 and colour bytes as read back from the uncompressed mesh; every key
    names GLB vertices that skin alike, so any of them gives the expected position."""
    files = read_bake(bakes["matrix", "float"])
    imported = godot.import_bake(files)
    prims = [p for _, ps in files.meshes for p in ps]
    glb = np.concatenate([p.positions for p in prims])
    uv1 = np.concatenate([p.uv1 for p in prims])
    color = np.concatenate([p.color for p in prims]).astype(np.float32) / 255.0
    keys = {}
    for i, k in enumerate(np.hstack([glb, uv1, color]).astype(np.float32)):
        keys.setdefault(k.tobytes(), i)
    v = imported.vertices
    godot_keys = np.hstack([v.position, v.uv1, v.color]).astype(np.float32)
    matched = np.array([keys[k.tobytes()] for k in godot_keys])
    want, _ = evaluate(files, 0, 0.4)
    assert np.array_equal(want[matched], want[imported.source])


# --- compression ------------------------------------------------------------------------------


def test_mesh_compression_keeps_the_indices_and_costs_one_position_step(bakes):
    """Godot's default compression on each surface: UV2 in 16 bits with the surface's uv_scale (the
    indices come back within 0.0625 and the shader rounds them), positions in 16-bit fractions of
    the surface's box, so a vertex moves by less than box / 65535 before skinning, which the bones'
    rotation keeps and their scale s stretches: within s / 65535 of the diagonal plus the GPU's
    1e-5. TEXCOORD_0, inside [0, 1], shares the scaling UV2 forces (2·max|uv|) and comes back
    within one 16-bit step of it. Normals arrive through the axis-angle frame within
    COMPRESSED_NORMAL_BOUND and are skinned as the decoder skins the same normals."""
    _gpu()
    files = read_bake(bakes["lbs", "half"])
    imported = godot.import_bake(files, compression=True)
    glb_uv0 = np.concatenate(godot._texcoord0(files))
    for s in imported.surfaces:
        assert s.compressed and np.all(s.uv_scale[2:] > 2.0)  # UV2 leaves [0, 1]: scaled
        assert np.all(s.uv_scale[:2] > 0.0) and np.all(s.uv_scale[:2] <= 2.0)  # so is UV
    step = imported.surfaces[0].uv_scale[:2] / 65535.0
    assert np.all(np.abs(imported.uv0 - glb_uv0[imported.source]) <= step + 1e-7)
    glb_n = np.concatenate([p.normals for _, ps in files.meshes for p in ps])
    err = np.linalg.norm(imported.in_source_order().normal - glb_n, axis=1)
    assert err.max() <= godot.COMPRESSED_NORMAL_BOUND, err.max()
    scale = float(np.abs(files.texture.image[..., 3]).max())  # lbs: texel 0's w is the bone's scale
    code = _compile("godot", bakes["lbs", "half"])
    pos, nrm = _worst_godot(files, code, imported, normals_from=_with_normals(files, imported))
    assert pos <= max(scale, 1.0) / 65535.0 + POSITION_REL and nrm <= NORMAL_ABS, (pos, nrm)
    destroyed = godot.import_bake(files, hdr_as_srgb=True)
    assert _worst_godot(files, code, destroyed)[0] > 0.01


def test_uv_scale_is_per_surface_shared_by_uv_and_uv2_and_counts_negative_values():
    inside = np.array([[0.0, 0.25], [1.0, 0.5]], np.float32)
    assert not godot.uv_scale(inside, inside).any()
    negative = np.array([[-0.5, 0.25], [0.75, 0.5]], np.float32)
    s = godot.uv_scale(negative, inside)  # only UV leaves [0, 1]: both sets are scaled
    assert np.allclose(s, [1.5, 1.0, 2.0, 1.0])
    got = godot._quantize_uv(negative, s[:2])
    assert np.abs(got - negative).max() <= 1.5 / 65535.0
    big = np.array([[3.0, 0.0], [-7.0, 2.0]], np.float32)
    assert np.allclose(godot.uv_scale(inside, big), [2.0, 1.0, 14.0, 4.0])


def test_compression_switches_itself_off_where_godot_does():
    """_parse_meshes keeps a surface uncompressed when it has no NORMAL, when it is flat in z, or
    when a tangent is not perpendicular to its normal (|t·n| > 1e-4)."""
    n = 4
    pos = np.array([[0, 0, 0.5], [1, 0, 0.5], [0, 1, 0.5], [1, 1, 0.2]], np.float32)
    nrm = np.tile(np.array([0, 0, 1], np.float32), (n, 1))
    tan = np.tile(np.array([1, 0, 0, 1], np.float32), (n, 1))
    base = EncodedVertices(pos, nrm, tan, np.zeros((n, 4), np.uint8), np.zeros((n, 2), np.float32), None)
    assert godot._why_uncompressed(base, True) == ""
    assert godot._why_uncompressed(base, False) == "meshes/force_disable_compression"
    assert "NORMAL" in godot._why_uncompressed(dataclasses.replace(base, normals=None), True)
    flat = pos.copy()
    flat[:, 2] = 0.0
    assert "flat" in godot._why_uncompressed(dataclasses.replace(base, positions=flat), True)
    leaning = tan.copy()
    leaning[0, :3] = [1.0, 0.0, 2e-4]
    assert "perpendicular" in godot._why_uncompressed(dataclasses.replace(base, tangents=leaning), True)
    leaning[0, :3] = [1.0, 0.0, 5e-5]
    assert godot._why_uncompressed(dataclasses.replace(base, tangents=leaning), True) == ""


def test_octahedral_storage_error_stays_within_its_derived_bound():
    """Unit vectors all over the sphere (both hemispheres, the folds, the poles) through
    _surface_set_data's 16-bit octahedral storage and the shader's decode; tangents keep their
    binormal sign."""
    rng = np.random.default_rng(7)
    v = rng.normal(size=(20000, 3)).astype(np.float32)
    v = np.vstack([v, np.eye(3), -np.eye(3), [[1, 1, 0], [-1, 0, -1e-7]]]).astype(np.float32)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    err = np.linalg.norm(godot.stored_normals(v) - v, axis=1)
    assert err.max() <= godot.OCTAHEDRAL_BOUND
    assert err.max() > 0.25 * godot.OCTAHEDRAL_BOUND  # the bound is not loose by orders
    sign = np.where(rng.random(len(v)) < 0.5, -1.0, 1.0).astype(np.float32)
    t = godot.stored_tangents(np.hstack([v, sign[:, None]]))
    assert np.array_equal(t[:, 3], sign)
    # y is raised to at least 1/32767 before the sign fold: one more half step of error there
    assert np.linalg.norm(t[:, :3] - v, axis=1).max() <= godot.OCTAHEDRAL_BOUND + 3.0 / 32767.0


def test_compressed_frames_stay_within_their_derived_bound():
    """Random tangent frames through the compressed surface's axis-angle storage (axis 16-bit
    octahedral, angle 16 bits with the binormal sign folded in) and the shader's
    axis_angle_to_tbn: normals and tangents within COMPRESSED_NORMAL_BOUND, signs kept."""
    rng = np.random.default_rng(5)
    n = rng.normal(size=(20000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t = np.cross(n, rng.normal(size=(20000, 3)))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    sign = np.where(rng.random(20000) < 0.5, -1.0, 1.0)
    got_n, got_t = godot.stored_frames_compressed(n.astype(np.float32), np.hstack([t, sign[:, None]]))
    err = np.linalg.norm(got_n - n, axis=1).max()
    assert 0.25 * godot.COMPRESSED_NORMAL_BOUND < err <= godot.COMPRESSED_NORMAL_BOUND, err
    assert np.linalg.norm(got_t[:, :3] - t, axis=1).max() <= godot.COMPRESSED_NORMAL_BOUND
    assert np.array_equal(got_t[:, 3], sign.astype(np.float32))


def test_godot_rule_set_translates_the_whole_emitted_shader(bakes):
    """Every rule of the .gdshader → GLSL rule set applies to the emitted shader, and nothing that
    only Godot's language has is left for glslang to see."""
    text = (bakes["lbs", "half"] / "shaders" / "godot" / "bonevat.gdshader").read_text()
    glsl, hits = godot.to_glsl(text)
    assert all(hits), list(zip([r[2] for r in godot.RULES], hits, strict=True))
    assert not [token for token in godot.GODOT_ONLY if token in glsl]


# --- playback through INSTANCE_CUSTOM's half floats -------------------------------------------


def test_packed_playback_keeps_start_within_its_bound_at_every_time_to_the_rollover():
    """Every start in [−4096, 4096) s (a grid of 2⁻⁴ s plus random float64 values) comes back
    from Godot's half custom data within START_BOUND = 2 · (2⁻¹¹ + 2⁻²⁴) s: the remainder in
    [0, 2) keeps 11 significant bits after the truncation, the coarse part is exact (checked
    bit for bit: make_half_float leaves it alone); beyond, to 32768 s, within |start| · 2⁻²¹ +
    START_BOUND. clip · 2 + loop comes back exactly for every clip below 1024 (clips and starts outside
    the layout are refused). The former layout
    (start in one half) loses up to 2 s near the 3600 s rollover."""
    rng = np.random.default_rng(7)
    starts = np.concatenate([np.arange(-4096.0, 4096.0, 2.0**-4), rng.uniform(-4096, 4096, 20000)])
    packed = np.array([playback_color(3, s, 1.0, True) for s in starts])
    got = godot.instance_custom(packed)
    assert np.array_equal(got[:, 1], packed[:, 1].astype(np.float32))  # the coarse part is exact
    err = np.abs(got[:, 1].astype(np.float64) + got[:, 2] - starts)
    assert err.max() <= START_BOUND, err.max()
    assert err.max() > START_BOUND / 4  # the bound is the truncation's, not slack
    far = rng.uniform(4096, 32767, 5000) * rng.choice([-1, 1], 5000)
    got_far = godot.instance_custom([playback_color(0, s, 1.0, False) for s in far])
    err_far = np.abs(got_far[:, 1].astype(np.float64) + got_far[:, 2] - far)
    assert np.all(err_far <= np.abs(far) * 2.0**-21 + START_BOUND), (err_far / np.abs(far)).max()
    clips = np.arange(1024)
    for loop in (False, True):
        r = godot.instance_custom([playback_color(int(c), 0.0, 1.0, loop) for c in clips])[:, 0]
        decoded = np.rint(r).astype(np.int64)
        assert np.array_equal(decoded >> 1, clips) and np.all((decoded & 1) == int(loop))
    for clip, start in ((1024, 0.0), (-1, 0.0), (0, 32768.0), (0, -40000.0)):
        with pytest.raises(ValueError, match="playback"):
            playback_color(clip, start, 1.0, True)
    near_rollover = np.arange(3000.0, 3600.0, 0.01)
    old = np.abs(godot.instance_custom(np.stack([near_rollover] * 4, 1))[:, 0] - near_rollover)
    assert old.max() > 1.9, old.max()


def test_speed_is_kept_to_one_part_in_1024():
    """The speed channel stays a single half: Godot's truncation keeps it within SPEED_REL_BOUND of
    the speed given (a clip time (TIME − start) · speed off by at most that fraction of itself),
    exactly where the speed has at most 11 significant bits."""
    rng = np.random.default_rng(3)
    speeds = rng.uniform(0.01, 8.0, 20000)
    got = godot.instance_custom([playback_color(0, 0.0, s, True) for s in speeds])[:, 3]
    rel = np.abs(got - speeds) / speeds
    assert rel.max() < SPEED_REL_BOUND and rel.max() > SPEED_REL_BOUND / 2, rel.max()
    for exact in (1.0, 1.25, 0.5, 2.0, 1.0 + 2.0**-10):
        assert godot.instance_custom(playback_color(0, 0.0, exact, True))[3] == exact


@pytest.mark.parametrize("start", [3000.123, 3599.377])
def test_late_start_plays_on_lavapipe_within_the_bound_where_the_old_layout_missed(bakes, start):
    """The emitted shader on INSTANCE_CUSTOM as Godot delivers it (halves), at engine times just
    after starts near the 3600 s rollover: the skinned positions match the decoder within 1e-5 of the
    diagonal at the clip time the shader computes, and that clip time lies within
    SPEED · START_BOUND + 2⁻²² · t of the exact (TIME − start) · SPEED (two float32 roundings of t);
    the former layout, on the same halves, would have played a clip time far outside it and (where
    the clip loops, so that the time shows) positions far outside 1e-5."""
    _gpu()
    files = read_bake(bakes["lbs", "float"])
    imported = godot.import_bake(files)
    code = _compile("godot", bakes["lbs", "float"])
    diag = _diagonals(files)[imported.source]
    d = files.meta["clips"][0]["duration"]
    for t, loop in ((0.37 * d, True), (1.3 * d + 0.01, True), (1.3 * d + 0.01, False)):
        time = float(np.float32(start + t / SPEED))
        exact = (time - start) * SPEED
        play = imported.playback(0, start, SPEED, loop)
        shader_t = godot.shader_clip_time(time, play)
        assert abs(shader_t - exact) <= SPEED * START_BOUND + 2.0**-22 * exact, (shader_t, exact)
        old_t = godot.former_clip_time(time, start, SPEED)
        assert abs(old_t - exact) > 50 * (SPEED * START_BOUND), (old_t, exact)
        pos = _run(code, imported, 0, t, loop, 3, start=start, time=time)[0][:, :3]
        # clamped past the end, every clip time plays the last pose: the old one is not told apart
        checks = ((shader_t, True), (old_t, False)) if loop else ((shader_t, True),)
        for clip_time, within in checks:
            want, _ = evaluate(files, 0, clip_time, loop=loop)
            err = _largest(np.linalg.norm(pos - want[imported.source], axis=1) / diag)
            assert (err <= POSITION_REL) == within, (start, t, loop, clip_time, err)
            if not within:
                assert err > 100 * POSITION_REL, err


# --- LOD generation's vertex merge ------------------------------------------------------------


def _coincident_rig() -> bytes:
    """A 130-joint chain (a wide11 bake) skinning one quad whose corner D is split into two
    coincident vertices, D and D', alike in position, normal, UV, weights and i0, i1, and different
    in i2, i3 (TEXCOORD_2): bones 12, 13 for D, 120, 125 for D'. The clip bends every joint."""
    from rigs import axis_angle

    from bonevat.io.gltf_builder import GltfBuilder

    b, nodes, parent = GltfBuilder(), [], None
    for i in range(130):
        parent = b.node(f"j{i}", parent, translation=[0, 0 if i == 0 else 0.01, 0])
        nodes.append(parent)
    pos = np.array([[0, 0, 0.1], [0.1, 0, 0.1], [0.1, 0.1, 0.1], [0, 0.1, 0.1], [0, 0.1, 0.1]], float)
    joints = np.array([[0, 1, 2, 3]] * 3 + [[10, 11, 12, 13], [10, 11, 120, 125]])
    weights = np.tile(np.array([102, 77, 51, 25]) / 255.0, (5, 1))  # exact in UNORM8
    attrs = {
        "POSITION": b.accessor(pos, bounds=True),
        "NORMAL": b.accessor(np.tile([0.0, 0.0, 1.0], (5, 1))),
        "TEXCOORD_0": b.accessor(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 1]], float)),
        "JOINTS_0": b.accessor(joints, np.uint16),
        "WEIGHTS_0": b.accessor(weights),
    }
    indices = b.accessor(np.array([0, 1, 3, 1, 2, 4]), np.uint32)
    mesh = b.mesh("quad", [{"attributes": attrs, "indices": indices, "mode": 4}])
    b.node("quad", mesh=mesh, skin=0)
    bind = np.repeat(np.eye(4)[None], 130, 0)
    bind[:, 1, 3] = np.arange(130) * 0.01
    b.skin(nodes, np.linalg.inv(bind))
    t = np.array([0.0, 1.0])
    b.animation("bend", [(n, "rotation", "LINEAR", t, axis_angle([0, 0, 1], [0.0, 0.5])) for n in nodes])
    return b.glb()


def test_lod_merge_would_swap_bones_of_coincident_wide11_vertices_unless_the_bake_tags_them(
    tmp_path, monkeypatch
):
    """Godot's LOD merge (current master: position, UV, UV2, normal, tangent sign and colour, not
    CUSTOM0) on a wide11 bake whose coincident D and D' differ only in TEXCOORD_2: without the
    encoder's alpha tag D' is merged into D, and a LOD draws D' with D's bones, far off; with it
    the colours differ, nothing is merged that skins differently, and every LOD vertex is exact.
    A merge that ignores colour (Godot 4.4 and older) still fuses them: the documented reason to
    switch LOD generation off there."""
    _gpu()
    import bonevat.stages.skins as skins

    src = tmp_path / "coincident.glb"
    src.write_bytes(_coincident_rig())
    with monkeypatch.context() as m:
        m.setattr(skins, "tag_coincident", lambda *a: 0)
        plain = read_bake(write_bake(bake(src, BakeOptions(precision="float")), tmp_path / "plain"))
    tagged = read_bake(write_bake(bake(src, BakeOptions(precision="float")), tmp_path / "tagged"))
    assert plain.meta["meshes"]["influences"]["layout"] == "wide11"
    p, t = plain.meshes[0][1][0], tagged.meshes[0][1][0]
    assert np.array_equal(p.color[3], p.color[4]) and np.array_equal(p.uv1[3], p.uv1[4])
    assert not np.array_equal(p.uv2[3], p.uv2[4])  # D and D' differ only in TEXCOORD_2
    assert t.color[3, 3] != t.color[4, 3] and np.array_equal(t.color[:, :3], p.color[:, :3])
    code = _compile("godot", tagged.folder)
    for files, hazard in ((plain, True), (tagged, False)):
        imported = godot.import_bake(files)
        rep = godot.lod_merge(imported)
        assert np.any(rep != np.arange(len(rep))) == hazard
        lod, _ = _worst_godot(files, code, imported, lod=rep)
        assert (lod > 0.01) if hazard else (lod <= POSITION_REL), lod
        assert _worst_godot(files, code, imported)[0] <= POSITION_REL  # LOD 0 is exact either way
    old_rule = godot.lod_merge(godot.import_bake(tagged), colors_compared=False)
    assert np.any(old_rule != np.arange(len(old_rule)))


def test_tagging_leaves_every_other_vertex_and_every_decoded_skin_alone():
    """Alpha is 255 except at positions shared by different TEXCOORD_2 pairs, where each pair gets
    its own value; the decoder reads no alpha in wide11, so bones and weights are unchanged."""
    from bonevat.decode import unpack_influences
    from bonevat.encode.lodsafe import tag_coincident

    pos = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0]], np.float32)
    uv2 = np.array([[5, 6], [7, 8], [5, 6], [9, 9], [9, 9], [1, 2]], np.float32)
    color = np.full((6, 4), 255, np.uint8)
    color[:, :3] = [100, 80, 50]
    uv1 = np.zeros((6, 2), np.float32)
    before = unpack_influences(color, uv1, uv2, "wide11")
    assert tag_coincident(pos, color, uv2) == 1
    assert color[:, 3].tolist() == [255, 254, 255, 255, 255, 255]
    after = unpack_influences(color, uv1, uv2, "wide11")
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))
