"""The house's layers (issue 30): the import-linter contracts in pyproject.toml hold (no circle, no import from a
lower floor to a higher one, no FMI code in the math), and an import inside a function is the exception, each
with its reason on the line."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ("fmus", "orchestrator")
MAX_LOCAL_IMPORTS = 40  # issue 30: fewer than this many imports inside functions in the whole tree


def test_the_import_contracts_hold() -> None:
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    if not Path(exe).is_file():
        pytest.skip("import-linter is not installed (pip install -e '.[test]' installs it, as CI does)")
    done = subprocess.run([exe, "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "0 broken" in done.stdout


def local_imports() -> list[tuple[str, int, str]]:
    """Every import statement inside a function of the tree: (file, line, the source line)."""
    found = []
    for folder in SOURCES:
        for path in sorted((ROOT / folder).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            lines = text.splitlines()
            for fn in ast.walk(ast.parse(text)):
                if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                    for node in ast.walk(fn):
                        if isinstance(node, ast.Import | ast.ImportFrom):
                            found.append((str(path.relative_to(ROOT)), node.lineno, lines[node.lineno - 1]))
    return sorted(set(found))


def test_imports_inside_functions_are_few_and_each_says_why() -> None:
    found = local_imports()
    assert len(found) < MAX_LOCAL_IMPORTS, "\n".join(f"{f}:{n}: {line.strip()}" for f, n, line in found)
    silent = [f"{f}:{n}: {line.strip()}" for f, n, line in found if "#" not in line]
    assert not silent, "an import inside a function says why on its line:\n" + "\n".join(silent)
