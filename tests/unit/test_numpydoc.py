"""Issue 30: every public function of the math (puma_plant, nmtf_controller), the co-simulation and the study
package says in numpydoc what it takes and what it gives: a Parameters section naming each parameter in order, a
Returns (or Yields) section where it returns a value."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("fmus/puma_plant", "fmus/nmtf_controller", "fmus/nmtf_controller/plus", "orchestrator/cosim",
            "orchestrator/study")
FILES = sorted(p for folder in PACKAGES for p in (ROOT / folder).glob("*.py"))


def public_functions(tree: ast.Module):
    """Module-level functions and the methods of module-level classes whose names do not start with ``_``."""
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and not node.name.startswith("_"):
            yield node.name, node
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef) and not item.name.startswith("_"):
                    yield f"{node.name}.{item.name}", item


def own_nodes(fn: ast.AST):
    """The nodes of ``fn``'s own body (not of the functions and classes defined inside it)."""
    todo = list(ast.iter_child_nodes(fn))
    while todo:
        node = todo.pop()
        yield node
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda | ast.ClassDef):
            todo.extend(ast.iter_child_nodes(node))


def section(doc: str, title: str) -> str | None:
    """The text of numpydoc section ``title`` (underlined with dashes), or None."""
    m = re.search(rf"^\s*{title}\n\s*-{{{len(title)}}}\n(.*?)(?=^\s*\w[\w ]*\n\s*-{{3,}}\n|\Z)", doc, re.M | re.S)
    return m.group(1) if m else None


def problems(path: Path) -> list[str]:
    out = []
    for name, fn in public_functions(ast.parse(path.read_text(encoding="utf-8"))):
        doc = ast.get_docstring(fn) or ""
        where = f"{path.relative_to(ROOT)}:{fn.lineno} {name}"
        if not doc:
            out.append(f"{where}: no docstring")
            continue
        args = [a.arg for a in (*fn.args.posonlyargs, *fn.args.args, *fn.args.kwonlyargs)
                if a.arg not in ("self", "cls")]
        args += [f"*{fn.args.vararg.arg}"] if fn.args.vararg else []
        args += [f"**{fn.args.kwarg.arg}"] if fn.args.kwarg else []
        if args:
            params = section(doc, "Parameters")
            if params is None:
                out.append(f"{where}: no Parameters section")
            else:
                names = re.findall(r"^ {0,8}(\**\w[\w, *]*?) ?(?::|$)", params, re.M)
                listed = [n.strip().lstrip("*") for line in names for n in line.split(",")]
                missing = [a for a in args if a.lstrip("*") not in listed]
                if missing:
                    out.append(f"{where}: Parameters does not name {', '.join(missing)}")
        nodes = list(own_nodes(fn))
        yields = any(isinstance(n, ast.Yield | ast.YieldFrom) for n in nodes)
        returns = any(isinstance(n, ast.Return) and n.value is not None
                      and not (isinstance(n.value, ast.Constant) and n.value.value is None) for n in nodes)
        if yields and section(doc, "Yields") is None and section(doc, "Returns") is None:
            out.append(f"{where}: yields but has no Yields section")
        elif returns and not yields and section(doc, "Returns") is None:
            out.append(f"{where}: returns a value but has no Returns section")
    return out


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_public_function_has_numpydoc_sections(path: Path) -> None:
    found = problems(path)
    assert not found, "\n".join(found)


def test_the_check_sees_a_missing_section(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text('def f(a, b):\n    """Adds.\n\n    Parameters\n    ----------\n    a : float\n        A.\n    """\n'
                   "    return a + b\n")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        assert problems(bad) == ["bad.py:1 f: Parameters does not name b",
                                 "bad.py:1 f: returns a value but has no Returns section"]
    finally:
        ROOT = saved
