"""The test tiers' table (``TIERS`` in tests/conftest.py, issue 30) cannot rot silently: every marker it uses is
registered in pyproject.toml, and every folder, file and test function it names exists."""

from __future__ import annotations

import ast
import functools
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TIER_MARKERS = {"slow", "interop", "dask"}


@pytest.fixture(scope="module")
def conftest(request: pytest.FixtureRequest):
    """tests/conftest.py as this session loaded it."""
    path = ROOT / "tests" / "conftest.py"
    (module,) = [p for p in request.config.pluginmanager.get_plugins() if getattr(p, "__file__", None)
                 and Path(p.__file__).resolve() == path]
    return module


def _registered() -> set[str]:
    options = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    return {line.split(":", 1)[0].strip() for line in options.get("markers", [])}


@functools.cache
def _test_names(path: Path) -> set[str]:
    """The test functions of a test file, as "name" or "Class::name"."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
        names |= {f"{cls.name}::{n.name}" for n in cls.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}
    return {n for n in names if n.split("::")[-1].startswith("test")}


def test_every_tier_marker_is_registered_in_pyproject(conftest) -> None:
    used = {marker for marker, _ in conftest.TIERS.values()}
    assert used == TIER_MARKERS  # the three tiers, all in use
    unregistered = used - _registered()
    assert not unregistered, f"register {unregistered} in pyproject.toml's [tool.pytest.ini_options] markers"


def test_every_entry_names_a_folder_a_file_or_a_test_function_that_exists(conftest) -> None:
    stale = []
    for key, (_, why) in conftest.TIERS.items():
        assert why.strip(), f"{key}: say why"
        path, _, function = key.partition("::")
        target = ROOT / path
        if key.endswith("/"):
            ok = target.is_dir() and any(target.rglob("test_*.py"))
        elif not function:
            ok = target.is_file() and target.name.startswith("test_") and target.suffix == ".py"
        else:  # a test function: all of its parameters (the table names no single parameter)
            ok = "[" not in function and target.is_file() and function in _test_names(target)
        if not ok:
            stale.append(key)
    assert not stale, f"TIERS names what does not exist: {stale}"


def test_no_entry_repeats_what_a_wider_one_says(conftest) -> None:
    tiers = conftest.TIERS
    repeated = []
    for key, (marker, _) in tiers.items():
        path = key.split("::", 1)[0]
        wider = [path] if "::" in key else []
        wider += [w for w in tiers if w.endswith("/") and path.startswith(w) and w != key]
        if any(tiers.get(w, ("",))[0] == marker for w in wider):
            repeated.append(key)
    assert not repeated, repeated


def test_the_most_specific_entry_decides(conftest, monkeypatch) -> None:
    monkeypatch.setattr(conftest, "TIERS", {
        "tests/a/": ("interop", "folder"), "tests/a/test_b.py": ("dask", "file"),
        "tests/a/test_b.py::test_c": ("slow", "test")})
    tier = conftest.tier_of
    assert tier("tests/a/test_x.py::test_y")[0] == "interop"
    assert tier("tests/a/deeper/test_x.py::test_y[1]")[0] == "interop"
    assert tier("tests/a/test_b.py::test_d")[0] == "dask"
    assert tier("tests/a/test_b.py::test_c[p-1::2]")[0] == "slow"
    assert tier("tests/a/test_b.py::test_cc") == ("dask", "file")
    assert tier("tests/ab/test_b.py::test_c") is None and tier("tests/a.py::test_c") is None
