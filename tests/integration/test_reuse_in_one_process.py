"""What an FMU cache reuses from run to run: each FMU file unpacked once (a replaced file is unpacked again, the
copies are removed when the process that made them exits), and the loaded libraries of FMUs whose binary is
our native loader (the process still exits cleanly)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from fmpy.fmi2 import FMU2Slave

from orchestrator.cosim import master
from orchestrator.cosim.fmu_cache import FmuCache, keeps_library


def test_the_same_file_is_unpacked_once(fmus: dict[str, Path]) -> None:
    cache = FmuCache()
    first, again = cache.unpacked(fmus["plant"]), cache.unpacked(fmus["plant"])
    assert again is first and Path(first.unzipdir, "modelDescription.xml").is_file()
    assert first.model_identifier == "PumaPlant" and "q[1]" in first.vr


def test_a_replaced_file_at_the_same_path_is_unpacked_again(fmus: dict[str, Path], tmp_path: Path) -> None:
    path = tmp_path / "some.fmu"
    shutil.copy(fmus["plant"], path)
    cache = FmuCache()
    before = cache.unpacked(path)
    shutil.copy(fmus["controller"], path)
    os.utime(path, ns=(0, path.stat().st_mtime_ns + 1))  # even within one clock tick
    after = cache.unpacked(path)
    assert (before.model_identifier, after.model_identifier) == ("PumaPlant", "NmtfController")
    assert after.unzipdir != before.unzipdir and Path(before.unzipdir).is_dir()


def test_the_unpacked_copies_are_removed_when_the_process_exits(fmus: dict[str, Path]) -> None:
    code = ("import sys; from orchestrator.cosim.fmu_cache import FmuCache; "
            "print(FmuCache().unpacked(sys.argv[1]).unzipdir)")
    done = subprocess.run([sys.executable, "-c", code, str(fmus["plant"])], capture_output=True, text=True,
                          timeout=120, check=True)
    unzipdir = Path(done.stdout.strip())
    assert unzipdir.name and not unzipdir.exists() and not unzipdir.parent.exists()


def test_our_built_fmus_say_that_their_library_may_stay_loaded(fmus: dict[str, Path]) -> None:
    """The native loader's exported marker, read from the loaded binary: a property of the built FMU."""
    cache = FmuCache()
    for label in ("plant", "controller"):
        u = cache.unpacked(fmus[label])
        real = Path(u.unzipdir, "binaries", "linux64", f"{u.model_identifier}.pythonfmu.so")
        fmu = cache.instance(u, label, None)
        assert keeps_library(fmu) == real.is_file() == True  # noqa: E712  (built with the loader here)
        cache.release(fmu, u, label)
        assert cache.idle_libraries == (1 if label == "plant" else 2)


def test_pythonfmus_own_binary_is_unloaded_after_use(fmus: dict[str, Path], tmp_path: Path) -> None:
    """An FMU without our loader (pythonfmu's binary in its place) is not kept: released, it is unloaded."""
    cache = FmuCache()
    u = cache.unpacked(fmus["plant"])
    binaries = Path(u.unzipdir, "binaries", "linux64")
    shutil.copy(binaries / "PumaPlant.pythonfmu.so", binaries / "PumaPlant.so")  # the loader replaced
    fmu = FMU2Slave(guid=u.guid, unzipDirectory=u.unzipdir, modelIdentifier=u.model_identifier,
                    instanceName="plant")
    fmu.instantiate()
    assert not keeps_library(fmu)
    cache.release(fmu, u, "plant")
    assert cache.idle_libraries == 0


def test_runs_sharing_a_cache_share_the_unpacked_copy_and_do_not_grow_sys_path(fmus: dict[str, Path]) -> None:
    from orchestrator import scenario
    from orchestrator.runner import setup_for

    s = scenario.load("case-ii")
    setup = setup_for(s, fmus)
    short = master.CoSimSetup(**{**setup.__dict__, "end_time": 0.01})
    cache = FmuCache()
    first = master.run(short, cache)
    length = len(sys.path)
    second = master.run(short, cache)
    assert len(sys.path) == length
    assert first.error is None and (first.columns["q[1]"] == second.columns["q[1]"]).all()
    assert cache.idle_libraries == 2 and first.setup_time > 0


def test_a_pool_worker_removes_the_copies_it_made_when_it_exits(fmus: dict[str, Path]) -> None:
    code = """
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from orchestrator.cosim.fmu_cache import FmuCache
def unpack(path):
    return FmuCache().unpacked(path).unzipdir
with ProcessPoolExecutor(1) as pool:  # this process has unpacked nothing: the worker makes its own folder
    child = Path(pool.submit(unpack, sys.argv[1]).result())
    print(child.is_dir())
print(child.exists(), child.parent.exists())
"""
    done = subprocess.run([sys.executable, "-c", code, str(fmus["plant"])], capture_output=True, text=True,
                          timeout=120, check=True)
    assert done.stdout.split() == ["True", "False", "False"]


def test_libraries_are_reused_across_runs_and_the_process_still_exits_cleanly(fmus: dict[str, Path]) -> None:
    code = """
import sys
from pathlib import Path
from orchestrator import scenario
from orchestrator.cosim import master
from orchestrator.cosim.fmu_cache import FmuCache
from orchestrator.runner import setup_for
setup = setup_for(scenario.load("case-ii"), {"plant": Path(sys.argv[1]), "controller": Path(sys.argv[2])})
short = master.CoSimSetup(**{**setup.__dict__, "end_time": 0.05})
cache = FmuCache()
runs = [master.run(short, cache) for _ in range(3)]
assert all(r.error is None for r in runs) and all((r.columns["q[2]"] == runs[0].columns["q[2]"]).all() for r in runs)
print(cache.idle_libraries, "idle libraries")
"""
    done = subprocess.run([sys.executable, "-c", code, str(fmus["plant"]), str(fmus["controller"])],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == ["2", "idle", "libraries"]  # one per FMU: each run took the last run's
    assert "free()" not in done.stderr and "corrupted" not in done.stderr
