"""The JSON Schemas of the file formats (schema/*.schema.json, generated from the serde types by
`cargo test -p testbed --test generated_docs`) against the shipped files: every scenario, study,
benchmark suite and controller file validates against the schema its first line names (taplo's
``#:schema`` directive, which editors read), and a bad file fails naming the field."""

import json
import tomllib
from pathlib import Path

import jsonschema
import pytest

ROOT = Path(__file__).resolve().parents[3]
FILES = sorted([*ROOT.glob("scenarios/**/*.toml"), *ROOT.glob("benchmarks/**/*.toml")])


def schema_named_by(path: Path) -> dict:
    first = path.read_text().split("\n", 1)[0]
    assert first.startswith("#:schema "), f"{path}: first line {first!r} names no schema"
    return json.loads((path.parent / first.removeprefix("#:schema ").strip()).read_text())


def errors(schema: dict, doc: dict) -> list[jsonschema.ValidationError]:
    validator = jsonschema.Draft7Validator(schema)
    return sorted(validator.iter_errors(doc), key=lambda e: list(e.absolute_path))


def describe(e: jsonschema.ValidationError) -> str:
    return f"{'.'.join(map(str, e.absolute_path)) or '(top level)'}: {e.message}"


def test_the_schemas_are_valid_draft_7():
    for p in sorted(ROOT.glob("schema/*.schema.json")):
        jsonschema.Draft7Validator.check_schema(json.loads(p.read_text()))


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(ROOT)) for p in FILES])
def test_every_shipped_file_validates_against_its_schema(path):
    errs = errors(schema_named_by(path), tomllib.loads(path.read_text()))
    assert not errs, "\n".join(describe(e) for e in errs)


def bad(text: str, old: str, new: str) -> dict:
    assert old in text, old
    return tomllib.loads(text.replace(old, new, 1))


@pytest.mark.parametrize(
    "old, new, field, says",
    [
        # A misspelt key of a section the scenario crate types.
        ("[plant]\n", "[plant]\ntime_step = 0.001\n", "plant", "'time_step' was unexpected"),
        # A wrong type.
        ("seed = ", "seed = \"one\"\n# seed = ", "seed", "is not of type 'integer'"),
        # A key of the ibuvs scheme, checked by the scheme's own typed configuration.
        ("[controller.scheme]\n", "[controller.scheme]\nk_yy = 3.0\n", "controller.scheme", "'k_yy' was unexpected"),
        # A fault of a kind that does not exist.
        ("[controller.scheme]\n", "[[faults]]\nkind = \"melt\"\nstart = 1.0\n\n[controller.scheme]\n", "faults.0", "is not valid under any of the given schemas"),
    ],
)
def test_a_bad_scenario_fails_naming_the_field(old, new, field, says):
    path = ROOT / "scenarios" / "eth_cam2.toml"
    errs = errors(schema_named_by(path), bad(path.read_text(), old, new))
    assert errs, "the bad scenario validated"
    described = [describe(e) for e in errs]
    assert any(d.startswith(field + ":") and says in d for d in described), described


def test_a_scheme_key_of_the_wrong_type_is_named():
    path = ROOT / "scenarios" / "eth_cam2.toml"
    doc = tomllib.loads(path.read_text())
    doc["controller"]["scheme"]["k_y"] = "fourteen"
    described = [describe(e) for e in errors(schema_named_by(path), doc)]
    assert any(d.startswith("controller.scheme.k_y:") for d in described), described
