"""The docs live in the repository: nothing points outside it, and every file a doc names by path exists."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
OUTSIDE = re.compile(r"\.\./shared|NOTES\.md|/work/|\.\./paper")  # the material the project was built from
PATH = re.compile(r"[\w.-]+(?:/[\w.-]+)+\.(?:py|md|toml|c|json|txt)")
NOT_IN_THE_TREE = ("results/", "resources/", "binaries/", "documentation/", "build/")  # outputs, FMU contents


def _tracked(*patterns: str) -> list[Path]:
    out = subprocess.run(["git", "ls-files", *patterns], cwd=ROOT, capture_output=True, text=True, check=True)
    return [ROOT / name for name in out.stdout.split()]


FILES = _tracked("*.md", "*.py", "*.toml", "*.c")


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_doc_or_docstring_refers_outside_the_repository(path: Path) -> None:
    if path == Path(__file__):
        return  # this file names what it looks for
    hits = [line.strip() for line in path.read_text(encoding="utf-8").splitlines() if OUTSIDE.search(line)]
    assert not hits, hits


@pytest.mark.parametrize("path", _tracked("*.md"), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_file_a_doc_names_by_path_exists(path: Path) -> None:
    named = {m for m in re.findall(r"`([^`\s]+)`", path.read_text(encoding="utf-8")) if PATH.fullmatch(m)}
    missing = [m for m in sorted(named) if not m.startswith(NOT_IN_THE_TREE)
               and not (ROOT / m).exists() and not (path.parent / m).exists()]
    assert not missing, missing
