"""The README stays a five-minute read, and its "What is where" names every module of the tree, each in the block of
its folder (or of a folder above it), and nothing that is not there."""

from __future__ import annotations

import fnmatch
import re
from pathlib import Path, PurePosixPath

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
ROOTS = ("fmus", "orchestrator", "tools", "benchmarks")  # the code a newcomer looks for
KINDS = (".py", ".toml", ".c")
SKIP = {"__pycache__", "_compiled"}
NAME = re.compile(r"[\w./*-]+\.(?:py|toml|c)\b")


def what_is_where(text: str) -> dict[str, str]:
    """Folder (``orchestrator/cosim/``) -> the text of its block in the README's "What is where": a line that starts
    with a folder at indent 0, or at indent 2 for a folder inside the last one, and the lines indented under it."""
    section = text[text.index("## What is where"):]
    start = section.index("```\n") + 4
    blocks: dict[str, str] = {}
    top = current = ""
    for line in section[start:section.index("```", start)].splitlines():
        indent = len(line) - len(line.lstrip())
        head = line.split()[0] if line.strip() else ""
        if head.endswith("/") and indent in (0, 2):
            current = head if indent == 0 else top + head
            top = head if indent == 0 else top
            blocks[current] = line[indent + len(head):]
        elif current:
            blocks[current] += "\n" + line
    return blocks


def modules(root: Path = ROOT) -> list[str]:
    """Every module and data file under ROOTS, relative to the repository (``__init__.py`` files are named by their
    package's folder)."""
    out = []
    for top in ROOTS:
        for path in (root / top).rglob("*"):
            rel = path.relative_to(root)
            if (path.is_file() and path.suffix in KINDS and path.name != "__init__.py"
                    and not SKIP & set(rel.parts) and not any(p.startswith(".") for p in rel.parts)):
                out.append(rel.as_posix())
    return sorted(out)


def unnamed(blocks: dict[str, str], files: list[str]) -> list[str]:
    """The files no block names: a file is named where the block of its folder, or of a folder above it, holds its
    path relative to that folder (``master.py``, ``cosim/master.py``) or, for data files, a pattern that matches it
    (``scenarios/*.toml``)."""
    missing = []
    for file in files:
        path = PurePosixPath(file)
        found = False
        for folder in (p for p in path.parents if f"{p.as_posix()}/" in blocks):
            rel = path.relative_to(folder).as_posix()
            names = NAME.findall(blocks[f"{folder.as_posix()}/"])
            if rel in names or (path.suffix != ".py" and any(fnmatch.fnmatchcase(rel, n) for n in names if "*" in n)):
                found = True
                break
        if not found:
            missing.append(file)
    return missing


def stale(blocks: dict[str, str], files: list[str]) -> list[str]:
    """The names in the blocks of ROOTS' folders that are no file there (a pattern: that matches none)."""
    have = set(files)
    out = []
    for folder, block in blocks.items():
        if not folder.startswith(tuple(f"{r}/" for r in ROOTS)):
            continue
        for name in NAME.findall(block):
            if "*" in name:
                if not fnmatch.filter(have, folder + name):
                    out.append(folder + name)
            elif folder + name not in have:
                out.append(folder + name)
    return out


def test_the_readme_is_at_most_250_lines() -> None:
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 250


def test_what_is_where_names_every_module() -> None:
    missing = unnamed(what_is_where(README.read_text(encoding="utf-8")), modules())
    assert not missing, f"README 'What is where' does not name: {missing}"


def test_what_is_where_names_no_module_that_is_not_there() -> None:
    gone = stale(what_is_where(README.read_text(encoding="utf-8")), modules())
    assert not gone, f"README 'What is where' names files that do not exist: {gone}"


def test_the_check_sees_a_module_left_out(tmp_path) -> None:
    """The checks can fail: a block without one of its folder's modules, or with a name of none."""
    blocks = {"orchestrator/": "cli.py, scenario.py + scenarios/*.toml", "orchestrator/cosim/": "master.py"}
    files = ["orchestrator/cli.py", "orchestrator/scenario.py", "orchestrator/scenarios/case-i.toml",
             "orchestrator/cosim/master.py", "orchestrator/cosim/recorder.py"]
    assert unnamed(blocks, files) == ["orchestrator/cosim/recorder.py"]
    assert stale(blocks, files[:-2]) == ["orchestrator/cosim/master.py"]
    assert unnamed({"orchestrator/": "*.py"}, ["orchestrator/cli.py"]) == ["orchestrator/cli.py"]  # .py by name only
