"""Results that are pure functions of their inputs and of the code that makes them, kept on disk between
processes: the checked PI designs (``design``) and the verdict's optima (``verdict``). An entry is named by a digest
of both, so a change to either is a miss, never a stale hit; one that cannot be written is no error."""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import importlib.util
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from nmtf_controller.plan import cache_dir

from .results import atomic


def folder(kind: str) -> Path:
    """``<cache>/<kind>``, the cache being ``$PUMA_NMTF_CACHE`` or ``~/.cache/puma-nmtf``."""

    return cache_dir() / kind


def code_digest(modules: Sequence[str], data: Sequence[tuple[str, str]] = (), dists: Sequence[str] = ()) -> str:
    """sha256 of the modules' sources, data files ((package, file name)) and installed distributions' versions."""
    h = hashlib.sha256()
    for module in modules:
        h.update(Path(importlib.util.find_spec(module).origin).read_bytes())
    for package, name in data:
        h.update(Path(importlib.util.find_spec(package).submodule_search_locations[0], name).read_bytes())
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
