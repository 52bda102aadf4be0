"""docs/fmus.md's variable tables are a fresh render of the FMU classes' VARIABLES (orchestrator.export.fmu_docs),
and each FMU ships the same table in its documentation."""

from __future__ import annotations

import dataclasses
import re

import pytest
from nmtf_controller import fmu as controller_fmu
from puma_plant import fmu as plant_fmu

from orchestrator.export import build, fmu_docs

PACKAGES = {"puma_plant": plant_fmu, "nmtf_controller": controller_fmu}


def test_docs_fmus_md_is_a_fresh_render_of_the_variable_tables() -> None:
    text = fmu_docs.DOC.read_text(encoding="utf-8")
    assert text == fmu_docs.render(text), f"docs/fmus.md is stale: run {fmu_docs.COMMAND}"
    assert fmu_docs.main(["--check"]) == 0
    assert sorted(m["package"] for m in fmu_docs.REGION.finditer(text)) == sorted(PACKAGES)


@pytest.mark.parametrize("package", list(PACKAGES))
def test_every_variable_of_each_fmu_has_its_row(package: str) -> None:
    table = fmu_docs.variable_table(fmu_docs.fmu_class(package))
    names = re.findall(r"^\| `([^`]+)` \|", table, re.M)
    want = [v.name if v.size is None else f"{v.name}[1..{v.size}]" for v in PACKAGES[package].VARIABLES]
    assert names == want
    assert f"| `{want[0]}` |" in fmu_docs.DOC.read_text(encoding="utf-8")


def test_a_changed_description_makes_the_docs_stale(monkeypatch, tmp_path) -> None:
    """The check can fail: a variable whose description changes no longer matches the page, and --check says so."""
    doc = tmp_path / "fmus.md"
    doc.write_text(fmu_docs.DOC.read_text(encoding="utf-8"), encoding="utf-8")
    assert fmu_docs.main(["--check", "--doc", str(doc)]) == 0
    row = plant_fmu.VARIABLES[0]
    changed = (dataclasses.replace(row, description=row.description + " (changed)"), *plant_fmu.VARIABLES[1:])
    monkeypatch.setattr(plant_fmu, "VARIABLES", changed)
    monkeypatch.setattr(plant_fmu.PumaPlant, "variables", changed)
    assert fmu_docs.main(["--check", "--doc", str(doc)]) == 1
    assert fmu_docs.main(["--doc", str(doc)]) == 0  # rewritten ...
    assert "(changed)" in doc.read_text(encoding="utf-8")
    assert fmu_docs.main(["--check", "--doc", str(doc)]) == 0  # ... and fresh again


def test_a_region_without_its_end_is_refused() -> None:
    with pytest.raises(ValueError, match="without its"):
        fmu_docs.render("<!-- generated: puma_plant variables -->\n| stale |\n")


@pytest.mark.parametrize("key", list(build.FMUS))
def test_each_fmu_ships_its_readme_with_the_generated_table(key: str, tmp_path) -> None:
    spec = build.FMUS[key]
    folder = build._documentation(spec, tmp_path)
    shipped = (folder / spec.readme).read_text(encoding="utf-8")
    readme = (spec.package_dir() / spec.readme).read_text(encoding="utf-8")
    assert shipped.startswith(readme.rstrip())
    assert shipped.endswith(fmu_docs.variable_table(fmu_docs.fmu_class(spec.package)))
