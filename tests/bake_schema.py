"""Every bake a test writes is checked against the published JSON Schema of bonevat.json
(src/bonevat/schema/, draft 2020-12) as it is written.

conftest.py installs :func:`validate_every_bake` for the whole session: it wraps
``bonevat.output._write_files``, the one function through which every ``write_bake`` (the API, the
CLI run in-process, batch) writes bonevat.json, so a test that imported ``write_bake`` before the
session started is covered too. A bonevat.json that breaks the schema makes that ``write_bake``
raise (the bake's temporary folder is removed, as for any failed bake, and nothing is written),
and :func:`no_schema_violation` fails the test at teardown even where the test caught the error
(a CLI run in-process turns it into exit status 70). Bakes written by a subprocess are not seen.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import pytest

#: Violations found since the last test's teardown, as "path: problem" lines.
VIOLATIONS: list[str] = []


class SchemaViolation(AssertionError):
    """A bake's bonevat.json breaks the published schema."""


def have_jsonschema() -> bool:
    try:
        import jsonschema  # noqa: F401
    except ImportError:
        return False
    return True


@cache
def validator():
    import jsonschema

    from bonevat.io.metadata import schema_document

    schema = schema_document()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def schema_errors(meta: dict) -> list[str]:
    """Every way ``meta`` breaks the schema, one line each (JSON path: message)."""
    return [
        f"{e.json_path}: {e.message[:300]}"
        for e in sorted(validator().iter_errors(meta), key=lambda e: list(e.absolute_path))
    ]


def check_written(path: Path) -> None:
    """Raise :class:`SchemaViolation` (and record it) if the bonevat.json at ``path`` breaks the schema."""
    errors = schema_errors(json.loads(path.read_text()))
    if errors:
        line = f"{path}: bonevat.json breaks the bonevat/2 schema: {'; '.join(errors[:5])}"
        VIOLATIONS.append(line)
        raise SchemaViolation(line)


@pytest.fixture(scope="session", autouse=True)
def validate_every_bake():
    """Wrap the writer of every bake for the session (no-op without jsonschema installed: the
    test of the check itself then fails under CI=true, skips elsewhere)."""
    import bonevat.output as output

    if not have_jsonschema():
        yield
        return
    original = output._write_files

    def checked(result, meta, files, folder, *args, **kwargs):
        original(result, meta, files, folder, *args, **kwargs)
        check_written(Path(folder) / output.METADATA_FILE)

    output._write_files = checked
    try:
        yield
    finally:
        output._write_files = original


@pytest.fixture(autouse=True)
def no_schema_violation():
    """Fail the test during which a bake broke the schema, even if the test swallowed the error."""
    yield
    if VIOLATIONS:
        found = list(VIOLATIONS)
        VIOLATIONS.clear()
        pytest.fail("\n".join(found), pytrace=False)
