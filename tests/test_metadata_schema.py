"""bonevat.json's versioned interface: the published JSON Schema of bonevat/2 describes what every
bake writes (tests/bake_schema.py validates each bake the tests write), the docs and the schema
name the same keys, a bonevat/1 bake (tests/fixtures/bonevat1, written by bonevat/1 code) still
verifies and evaluates, and every reader refuses a schema it does not know in one line."""

from __future__ import annotations

import copy
import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from bake_schema import VIOLATIONS, SchemaViolation, have_jsonschema, schema_errors
from conftest import IN_CI, ROOT, asset, need_tool

from bonevat.cli import main

FIXTURE = ROOT / "tests" / "fixtures" / "bonevat1" / "RiggedSimple"
DOCS = ROOT / "docs" / "metadata.md"


@pytest.fixture(scope="module")
def jsonschema_installed():
    need_tool(have_jsonschema(), "python package jsonschema (the test extra)")


@pytest.fixture(scope="module")
def small_bake(tmp_path_factory, jsonschema_installed):
    """RiggedSimple baked as bonevat/2 with the options of the bonevat/1 fixture."""
    from bonevat.bake import BakeOptions, bake
    from bonevat.output import write_bake

    result = bake(asset("RiggedSimple"), BakeOptions(precision="half", engines=("three",)))
    return result, write_bake(result, tmp_path_factory.mktemp("schema") / "RiggedSimple")


def _meta(folder):
    return json.loads((folder / "bonevat.json").read_text())


# --- the schema and the check of every bake ---


def test_a_bake_that_breaks_the_schema_is_stopped_as_it_is_written(small_bake, tmp_path, monkeypatch):
    """The session-wide check is installed and runs: a bonevat.json with an undeclared key and a
    mode outside the enum makes write_bake raise, and leaves nothing behind."""
    import bonevat.output as output
    from bonevat.io.metadata import build_metadata

    def planted(result, files):
        meta = build_metadata(result, files)
        meta["mode"] = "skeletal"
        meta["texture"]["layout"]["frames_per_row"] = 1
        return meta

    monkeypatch.setattr(output, "build_metadata", planted)
    out = tmp_path / "bad"
    with pytest.raises(SchemaViolation) as caught:
        output.write_bake(small_bake[0], out)
    VIOLATIONS.clear()  # this test's violation is the expected one
    text = str(caught.value)
    assert "$.mode" in text and "'skeletal' is not one of" in text
    assert "frames_per_row" in text
    assert not out.exists() and list(tmp_path.iterdir()) == []


def _mutations(meta):
    """(what, mutated copy) pairs, each breaking one rule of the schema."""

    def edit(fn):
        m = copy.deepcopy(meta)
        fn(m)
        return m

    unreal = {"name": "unreal", "files": ["shaders/unreal/x.ush"], "row_origin": "top"}
    return [
        ("schema string", edit(lambda m: m.update(schema="bonevat/1"))),
        ("precision enum", edit(lambda m: m.update(precision="double"))),
        ("format follows precision", edit(lambda m: m["texture"].update(format="RGBA32F"))),
        ("required rows_per_frame", edit(lambda m: m["texture"]["layout"].pop("rows_per_frame"))),
        ("required w0_low_bits", edit(lambda m: m["meshes"]["influences"].pop("w0_low_bits"))),
        ("weight_bits enum", edit(lambda m: m["meshes"]["influences"].update(weight_bits=12))),
        ("keep has no slot", edit(lambda m: m["root_motion"].update(slot=3))),
        ("bone modes list engines", edit(lambda m: m.pop("engines"))),
        ("refused engine has no files", edit(lambda m: m["engines"][0].update(refused="x"))),
        ("an engine entry states its conventions", edit(lambda m: m["engines"].append(unreal))),
        ("importer is a string", edit(lambda m: m["engines"][0].update(importer=5))),
        ("undeclared top-level key", edit(lambda m: m.update(extra=1))),
        ("vector of three", edit(lambda m: m["bones"][0].update(pivot=[0.0, 1.0]))),
    ]


def test_the_schema_refuses_each_broken_rule_and_takes_engine_extensions(small_bake):
    """A real bake validates; each single mutation breaking a rule (required key, enum, the
    precision/format pairing, keep's null slot, the engines of bone modes) does not; an engine
    entry may carry keys of its own (the Unreal profile's optional importer / version strings)."""
    meta = _meta(small_bake[1])
    assert schema_errors(meta) == []
    for what, bad in _mutations(meta):
        assert schema_errors(bad), f"the schema let through: {what}"
    extended = copy.deepcopy(meta)
    extended["engines"][0].update(importer="interchange", version="5.4", note={"any": "thing"})
    assert schema_errors(extended) == []


def _schema_keys(node, defs, prefix=""):
    """Dotted key paths the schema declares, as docs/metadata.md writes them (lists as ``[]``)."""
    out = set()
    if "$ref" in node:
        node = defs[node["$ref"].rsplit("/", 1)[-1]]
    for sub in node.get("anyOf", []) + node.get("oneOf", []):
        out |= _schema_keys(sub, defs, prefix)
    if "items" in node and isinstance(node["items"], dict):
        out |= _schema_keys(node["items"], defs, prefix + "[]")
    for key, sub in node.get("properties", {}).items():
        path = f"{prefix}.{key}" if prefix else key
        out.add(path)
        out |= _schema_keys(sub, defs, path)
    return out


def test_the_schema_and_the_docs_name_the_same_keys():
    from bonevat.io.metadata import schema_document

    schema = schema_document()
    declared = _schema_keys(schema, schema["$defs"])
    documented = set(re.findall(r"^\| `([^`]+)` \|", DOCS.read_text(), flags=re.M))
    # bind_to_scene is a 4×4 list of lists: its rows have no keys of their own
    assert declared - documented == set(), "in the schema, not in docs/metadata.md"
    assert documented - declared == set(), "in docs/metadata.md, not in the schema"


def test_the_schema_ships_in_the_package_and_docs_link_it():
    from importlib.resources import files

    from bonevat.io.metadata import SCHEMA, SCHEMA_FILE, schema_document

    assert files("bonevat").joinpath(SCHEMA_FILE).is_file()
    schema = schema_document()
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["properties"]["schema"] == {"const": SCHEMA}
    assert f"src/bonevat/{SCHEMA_FILE}" in DOCS.read_text()


# --- bonevat/1 still reads ---


def test_the_bonevat1_fixture_is_a_bonevat1_bake():
    meta = _meta(FIXTURE)
    assert meta["schema"] == "bonevat/1" and meta["source"]["path"].startswith("source/")


def test_a_bonevat1_bake_verifies(capsys):
    """verify reads the bonevat/1 fixture (upgraded in memory) and holds it to the source rig
    within the usual tolerances: the old keys still mean what they meant."""
    assert main(["verify", str(FIXTURE)]) == 0
    assert "PASS" in capsys.readouterr().out


def test_a_bonevat1_bake_evaluates_like_a_bonevat2_bake_of_the_same_source(small_bake, tmp_path):
    """eval of the /1 fixture writes what the decoder computes, and that is the pose a fresh /2
    bake of the same source and options gives: at a sampled frame each decode is within its own
    recorded texture drift + transform fit error (scene units, worst vertex over every sampled
    frame) of the rig, so the two are within the sum of both, plus float32 rounding of the
    coordinates (1e-6 of the diagonal is ~8 ulps at the largest coordinate)."""
    from bonevat.decode import evaluate
    from bonevat.io.bake_reader import read_bake

    old = read_bake(FIXTURE)
    new = read_bake(small_bake[1])
    assert old.meta["schema"] == new.meta["schema"] == "bonevat/2"  # upgraded as read
    clip = old.meta["clips"][0]
    t = 137 / clip["rate"]  # a sampled frame, mid-clip
    npy = tmp_path / "old.npy"
    assert main(["eval", str(FIXTURE), "--clip", clip["name"], "--time", str(t), "-o", str(npy)]) == 0
    got = np.load(npy)
    np.testing.assert_array_equal(got, evaluate(old, 0, t)[0])
    want = evaluate(new, new.clip_index(clip["name"]), t)[0]
    rest = evaluate(new, 0, 0.0)[0]
    diag = old.meta["accuracy"]["diagonal"]
    acc = [m["accuracy"] for m in (old.meta, new.meta)]
    bound = sum(a["texture_drift"] + a["transform_fit_error"] for a in acc) + 1e-6 * diag
    assert float(np.abs(got - want).max()) <= bound
    assert float(np.abs(want - rest).max()) > 10 * bound  # the frame is a pose, not the rest


# --- every reader refuses a schema it does not know ---

UNKNOWN = [
    ("bonevat/3", '"bonevat/3"'),
    ("garbage", '"garbage"'),
    (42, "42"),
    (None, "null"),
]


def _planted(tmp_path, schema=..., text=None):
    folder = tmp_path / "bake"
    shutil.copytree(FIXTURE, folder)
    meta = _meta(folder)
    if schema is ...:
        meta.pop("schema")
    else:
        meta["schema"] = schema
    (folder / "bonevat.json").write_text(text if text is not None else json.dumps(meta))
    return folder


def _refused(args, capsys):
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize(("schema", "shown"), UNKNOWN)
def test_every_command_refuses_an_unknown_schema_in_one_line(tmp_path, capsys, schema, shown):
    folder = _planted(tmp_path, schema)
    commands = [
        ["verify", str(folder)],
        ["eval", str(folder), "--clip", "Anim_0_Armature", "--time", "0", "-o", str(tmp_path / "p.npy")],
        ["preview", str(folder), "-o", str(tmp_path / "p.png")],
        ["view", str(folder), "--port", "0"],
    ]
    want = f"{folder / 'bonevat.json'}: has schema {shown}; this bonevat reads bonevat/1 and bonevat/2"
    for args in commands:
        assert want in _refused(args, capsys)
    assert not (tmp_path / "p.npy").exists() and not (tmp_path / "p.png").exists()


@pytest.mark.parametrize(
    ("text", "says"),
    [(None, "has no 'schema' key"), ("[1, 2]", "holds a JSON list"), ("{", "is not valid JSON")],
)
def test_a_bonevat_json_without_a_schema_is_refused_in_one_line(tmp_path, capsys, text, says):
    folder = _planted(tmp_path, text=text)
    line = _refused(["verify", str(folder)], capsys)
    assert line.startswith(f"bonevat: error: {folder / 'bonevat.json'}: {says}")


def test_bonevat_three_refuses_an_unknown_schema_in_one_line(tmp_path):
    """The shipped bonevat-three module (node, the module as the browser loads it): loadBake reads
    bonevat.json through the fetch it is given and throws one line for a schema it does not know,
    before fetching anything else; checkSchema takes bonevat/1 and bonevat/2."""
    node = shutil.which("node")
    need_tool(node is not None and (ROOT / "node_modules" / "three").exists(), "node + three (npm ci)")
    module = ROOT / "src" / "bonevat" / "web" / "bonevat-three" / "bonevat-three.js"
    meta = _meta(FIXTURE)
    script = """
const { loadBake, checkSchema } = await import(process.argv[1]);
const meta = JSON.parse(process.argv[2]);
const out = { accepted: [], refused: [], fetched: [] };
for (const schema of ["bonevat/1", "bonevat/2"]) out.accepted.push(checkSchema({ ...meta, schema }).schema);
for (const schema of ["bonevat/3", "garbage", 42, null, undefined]) {
  const fetch = async (url) => {
    out.fetched.push(url);
    return { ok: true, status: 200, text: async () => JSON.stringify({ ...meta, schema }) };
  };
  try { await loadBake("/bakes/old/", { fetch }); out.refused.push(null); }
  catch (e) { out.refused.push(e.message); }
}
console.log(JSON.stringify(out));
"""
    proc = subprocess.run(
        [node, "--input-type=module", "-e", script, module.as_uri(), json.dumps(meta)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["accepted"] == ["bonevat/1", "bonevat/2"]
    reads = "; this module reads bonevat/1 and bonevat/2"
    shown = ['"bonevat/3"', '"garbage"', "42", "null", "none"]
    assert out["refused"] == [f"bonevat: /bakes/old/bonevat.json has schema {s}{reads}" for s in shown]
    assert out["fetched"] == ["/bakes/old/bonevat.json"] * 5  # nothing past bonevat.json


def test_jsonschema_is_only_needed_by_the_tests():
    """Reading a bake refuses by the schema string alone: bonevat's runtime never imports jsonschema."""
    import sys

    code = (
        "import sys; from bonevat.io.bake_reader import read_bake; read_bake(sys.argv[1]);"
        " print('jsonschema' in sys.modules)"
    )
    cmd = [sys.executable, "-c", code, str(FIXTURE)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_under_ci_the_check_of_every_bake_is_on():
    if IN_CI:
        assert have_jsonschema(), "jsonschema (the test extra) must be installed under CI=true"
    need_tool(have_jsonschema(), "python package jsonschema (the test extra)")
    import bonevat.output as output

    assert output._write_files.__name__ == "checked"


def test_batch_rebakes_an_output_of_another_schema(tmp_path, monkeypatch, jsonschema_installed):
    """The batch's build hash holds the schema: an output written under another schema (an older
    bonevat of the same version number) is baked again, not reported up to date."""
    import bonevat.batch as batch

    item = batch.Item("rs", (str(asset("RiggedSimple")),), str(tmp_path / "rs"), {"precision": "half"})
    assert batch.run_item(item).status == "baked"
    assert batch.run_item(item).status == "up to date"
    monkeypatch.setattr(batch, "SCHEMA", "bonevat/1")
    assert batch.run_item(item).status == "baked"
