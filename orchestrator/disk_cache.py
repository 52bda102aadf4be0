"""Results that are pure functions of their inputs and of the code that makes them, kept on disk between
processes: the checked PI designs (``design``) and the verdict's optima (``verdict``). An entry is named by a digest
of both, so a change to either is a miss, never a stale hit; one that cannot be written is no error."""

from __future__ import annotations

import ast
import contextlib
import functools
import hashlib
import importlib.metadata
import importlib.util
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from nmtf_controller.library import cache_dir

from .results import atomic


def folder(kind: str) -> Path:
    """``<cache>/<kind>``, the cache being ``$PUMA_NMTF_CACHE`` or ``~/.cache/puma-nmtf``."""

    return cache_dir() / kind


OURS = ("orchestrator", "nmtf_controller", "puma_plant", "nmtf_fmi")  # the packages whose code a digest follows


def source_of(module: str) -> Path | None:
    """The source file of ``module`` (a package's ``__init__.py``), found without importing anything; None where
    the dotted name is no module of ours (``package.module.name``: a name inside a module)."""
    parts = module.split(".")
    if parts[0] not in OURS:
        return None
    spec = importlib.util.find_spec(parts[0])  # a top-level name: located, not imported
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))).joinpath(*parts[1:])
    candidates = [path / "__init__.py"] if len(parts) == 1 else [path.with_suffix(".py"), path / "__init__.py"]
    return next((c for c in candidates if c.is_file()), None)


def import_closure(roots: Sequence[str]) -> list[str]:
    """The modules of ours that ``roots`` import, directly or not, read from the sources (every import statement,
    those inside functions too, and the packages above each module: their ``__init__`` runs first), sorted.
    Nothing is imported to find them."""
    seen: dict[str, Path] = {}
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = source_of(name)
        if path is None:
            continue
        seen[name] = path
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_bytes())):
            if isinstance(node, ast.Import):
                found = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = importlib.util.resolve_name("." * node.level + (node.module or ""), package) \
                    if node.level else node.module or ""
                found = [base, *(f"{base}.{a.name}" for a in node.names)]  # ``from . import x``: x may be a module
            else:
                continue
            for module in found:
                parts = module.split(".")
                todo += [".".join(parts[:i]) for i in range(1, len(parts) + 1)]
    return sorted(seen)


@functools.cache
def code_digest(roots: tuple[str, ...], dists: tuple[str, ...] = ()) -> str:
    """sha256 of the code ``roots`` run: the sources of their :func:`import_closure`, the data files (``*.toml``)
    beside those modules, and the versions of the installed distributions ``dists``. Nothing is listed by hand,
    so a module a result comes to depend on cannot be left out."""
    h = hashlib.sha256()
    folders: set[Path] = set()
    for module in import_closure(roots):
        path = source_of(module)
        assert path is not None  # import_closure names only modules with a source
        folders.add(path.parent)
        h.update(f"{module}\0".encode())
        h.update(path.read_bytes())
    for data in sorted(p for folder in folders for p in folder.glob("*.toml")):
        h.update(f"{data.name}\0".encode())
        h.update(data.read_bytes())
    h.update(" ".join(importlib.metadata.version(d) for d in dists).encode())
    return h.hexdigest()


def entry(kind: str, inputs: Any, code: str, suffix: str) -> Path:
    """The file of ``inputs`` (by their repr) made by ``code`` (a :func:`code_digest`)."""
    return folder(kind) / f"{hashlib.sha256(repr((inputs, code)).encode()).hexdigest()[:32]}{suffix}"


def store(path: Path, write: Callable[[IO], None], binary: bool = False) -> None:
    """``write`` the entry atomically; a cache that cannot be written is no error (the next run computes again)."""
    with contextlib.suppress(OSError), atomic(path, binary=binary) as f:
        write(f)


@contextlib.contextmanager
def exclusive(path: Path) -> Iterator[None]:
    """Hold an advisory lock on ``path``'s entry while the block runs (``<path>.lock``, fcntl): the processes of a
    study that need the same entry at once (two laws on one move want one optimum) compute it once, the others
    wait and then read it. Where no lock can be taken (a read-only cache, no fcntl) the block just runs."""
    try:
        import fcntl  # here: POSIX only; elsewhere the block runs unlocked (below)

        path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(path.with_name(path.name + ".lock"), "a")  # noqa: SIM115 (held across the yield)
    except (ImportError, OSError):
        yield
        return
    with handle:
        with contextlib.suppress(OSError):
            fcntl.flock(handle, fcntl.LOCK_EX)
        yield
