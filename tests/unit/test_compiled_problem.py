"""The compiled NMTF+ problem is verified before it is loaded or shipped (issue 32 C1, P9, P10): a truncated or
overwritten library in the cache is never dlopen-ed (a truncated one killed the process with SIGBUS), it is
removed and rebuilt, and where it cannot be the reason is said. CasADi is in the test extra; CI runs all of this."""

from __future__ import annotations

import shutil

import pytest
from nmtf_controller import plan

pytest.importorskip("casadi", reason="the compiled problem needs the optimal extra (casadi)")


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    """An empty cache of its own holding a copy of this machine's verified library (and no shipped one)."""
    good = plan.find_library()
    assert good is not None and plan.verified(good)
    monkeypatch.setenv(plan.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(plan, "COMPILED_DIR", tmp_path / "shipped")
    lib = plan.cache_dir() / plan.library_name()
    lib.parent.mkdir(parents=True)
    shutil.copy2(good, lib)
    shutil.copy2(plan.manifest_of(good), plan.manifest_of(lib))
    return lib


@pytest.mark.parametrize("damage", ["truncated", "random bytes", "no manifest", "another library's manifest"])
def test_a_damaged_cache_entry_is_never_loaded_and_is_removed(cache, damage: str) -> None:
    data = cache.read_bytes()
    if damage == "truncated":
        cache.write_bytes(data[:100_000])
    elif damage == "random bytes":
        cache.write_bytes(bytes(range(256)) * 400)
    elif damage == "no manifest":
        plan.manifest_of(cache).unlink()
    else:
        plan.manifest_of(cache).write_text("0" * 64 + f" {len(data)}\n")
    lib, why = plan.locate_library(compile_missing=False)
    assert lib is None and f"the cached {cache} failed its size and digest check (removed)" in why
    assert not cache.exists() and not plan.manifest_of(cache).exists()


def test_a_verified_entry_is_found_and_a_damaged_one_rebuilt(cache) -> None:
    assert plan.locate_library(compile_missing=False) == (cache, "")
    cache.write_bytes(cache.read_bytes()[:100_000])
    lib, why = plan.locate_library()  # compiles (about 15-30 s)
    assert lib == cache and why == "" and plan.verified(cache)


def test_a_read_only_cache_says_it_cannot_be_written_not_that_there_is_no_compiler(cache, monkeypatch) -> None:
    cache.unlink()

    def read_only(dest, drive=False):  # what compile_library meets in a folder it may not write (root in CI may
        # write anywhere)
        raise PermissionError(13, "Permission denied", str(dest.parent))

    monkeypatch.setattr(plan, "compile_library", read_only)
    lib, why = plan.locate_library()
    assert lib is None and "cannot be compiled into" in why and "Permission denied" in why
