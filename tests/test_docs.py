"""docs/case-file.md is generated from shakecli/case/schema.py and must stay current.

If this fails, regenerate it: ``shakecli keys --markdown > docs/case-file.md``.
"""
from __future__ import annotations

import re
from pathlib import Path

from typer.testing import CliRunner

from shakecli.case.reference import case_file_reference
from shakecli.case.schema import CRITERIA, ENV_KEYS, KEYS, REFERENCE, REQUIRED, SINE_KEYS
from shakecli.cli import app

DOC = Path(__file__).resolve().parent.parent / "docs" / "case-file.md"


def test_case_file_reference_is_current():
    assert DOC.read_text(encoding="utf-8") == case_file_reference(), (
        "docs/case-file.md is stale: run `shakecli keys --markdown > docs/case-file.md`")


def test_keys_markdown_prints_the_same_reference():
    result = CliRunner().invoke(app, ["keys", "--markdown"])
    assert result.exit_code == 0
    assert result.stdout == case_file_reference()


def test_reference_documents_every_key_with_unit_default_and_range():
    text = case_file_reference()
    rows = {m.group(1): m.group(0) for m in re.finditer(r"^\| `([^`]+)` \|.*$", text, re.M)}
    for k in (*KEYS, *SINE_KEYS, *ENV_KEYS):
        row = rows[k.path]
        if k.default is REQUIRED:
            assert "**required**" in row, k.path
        if k.lo is not None and k.dim not in ("str", "enum", "int"):
            assert f"{k.lo:g} … {k.hi:g}" in row, k.path
        for c in k.choices:
            assert f"`{c}`" in row, k.path
    for name in (*CRITERIA, *REFERENCE):
        assert name in rows, name
    # a few rows spelled out: the unit column is SI
    assert "| Pa |" in rows["operating.supply_pressure"]
    assert "| m² |" in rows["cylinder.piston_area"]
    assert "| A/m |" in rows["controller.kp"]


def _minimal_case_block(text: str) -> str:
    section = text.split("## Minimal complete case", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"^```toml\n(.*?)^```$", section, re.S | re.M)
    assert len(blocks) == 1, "the section holds one TOML block"
    return blocks[0]


def test_the_minimal_complete_case_of_the_docs_validates(tmp_path):
    """docs/case-file.md, "Minimal complete case": the required keys only (and the one key the
    default valve needs besides them), which `shakecli validate` accepts as it is."""
    import tomllib

    block = _minimal_case_block(DOC.read_text(encoding="utf-8"))
    case = tmp_path / "minimal.toml"
    case.write_text(block, encoding="utf-8")
    result = CliRunner().invoke(app, ["validate", str(case)])
    assert result.exit_code == 0, result.stderr
    assert result.stdout.strip() == f"{case}: ok"

    def flat(d, prefix=""):
        for k, v in d.items():
            yield from flat(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}"]

    given = set(flat(tomllib.loads(block)))
    required = {k.path for k in KEYS if k.default is REQUIRED}
    assert required <= given, required - given
    assert given - required == {"valve.catalog.rated_flow"}  # nothing optional beyond what validate needs
