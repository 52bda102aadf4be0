"""What makes a second `nmtf run` fast, and must never make it wrong: FMUs built once per digest of what they ship,
a checked PI design kept on disk per inputs and code, and figures drawn in a process of their own."""

from __future__ import annotations

import functools
import os
import pickle
import shutil
from pathlib import Path

import pytest

from orchestrator import design as pi_design
from orchestrator import plots, scenario
from orchestrator.export import build


def test_the_build_digest_changes_with_any_shipped_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    spec = build.FMUS["plant"]
    before = build.build_digest(spec)
    assert build.build_digest(spec) == before  # stable
    copy = tmp_path / "puma_plant"
    shutil.copytree(spec.package_dir(), copy, ignore=shutil.ignore_patterns("__pycache__"))
    original = build.FmuSpec.package_dir
    monkeypatch.setattr(build.FmuSpec, "package_dir", lambda self, name=None: copy if (name or self.package)
                        == "puma_plant" else original(self, name))
    assert build.build_digest(spec) == before  # the same files elsewhere
    (copy / "puma600.toml").write_text((copy / "puma600.toml").read_text() + "\n# changed\n")
    assert build.build_digest(spec) != before


def test_cached_fmus_builds_once_and_then_reuses_the_file(tmp_path: Path) -> None:
    first = build.cached_fmus(("plant",), tmp_path)
    stamp = first["plant"].stat().st_mtime_ns
    again = build.cached_fmus(("plant",), tmp_path)
    assert again == first and again["plant"].stat().st_mtime_ns == stamp
    assert [p.name for p in tmp_path.iterdir()] == [first["plant"].parent.name]  # no staging left behind


def test_a_checked_design_is_read_back_equal_and_a_corrupt_entry_is_designed_again(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PUMA_NMTF_CACHE", str(tmp_path))
    s = scenario.load("case-i")
    fresh = pi_design.design_for_scenario(s)
    (entry,) = (tmp_path / "designs").iterdir()
    read = pi_design.design_for_scenario(s)
    assert read is not fresh and read.gains == fresh.gains and read.b_p == fresh.b_p and read.ok == fresh.ok
    assert read.verification == fresh.verification and read.verification.ok
    entry.write_bytes(b"not a pickle")
    assert pi_design.design_for_scenario(s).gains == fresh.gains
    assert pickle.loads(entry.read_bytes()).gains == fresh.gains  # rewritten
    other = pi_design.design_for_scenario(scenario.load("case-ii"))
    assert other.gains != fresh.gains and len(list((tmp_path / "designs").iterdir())) == 2


def _fails(path: Path) -> Path:
    raise ValueError(f"cannot draw {path.name}")


def _writes(path: Path) -> Path:
    path.write_text("drawn")
    return path


@pytest.mark.parametrize("where", ["renderer", "draw"])
def test_figures_are_drawn_and_a_failure_is_raised_here(tmp_path: Path, where: str) -> None:
    good = [(tmp_path / f"{i}.png", functools.partial(_writes, tmp_path / f"{i}.png")) for i in range(3)]
    if where == "renderer":
        with plots.Renderer() as r:
            assert r.finish(good) == [p for p, _ in good]
    else:
        assert plots.draw(good) == [p for p, _ in good]
    assert all(p.read_text() == "drawn" for p, _ in good)
    bad = [*good, (tmp_path / "bad.png", functools.partial(_fails, tmp_path / "bad.png"))]
    with pytest.raises(ValueError, match=r"cannot draw bad\.png"):
        if where == "renderer":
            with plots.Renderer() as r:
                r.finish(bad)
        else:
            plots.draw(bad)


def test_a_renderer_left_unused_ends_its_process() -> None:
    with plots.Renderer() as r:
        pid = r._pid
    assert pid == 0 or not _alive(pid)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


