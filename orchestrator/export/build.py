"""Build the FMUs with pythonfmu's ``FmuBuilder``: stage each FMU script and the packages it ships, then build.

pythonfmu imports the script from its own folder, so each FMU is staged in a temporary folder::

    <stage>/<module>.py      the FMU script: one import of the FMU class from <package>/fmu.py
    <stage>/<package>/ ...   every package it ships, copied whole (no caches)
    <stage>/requirements.txt what the host's Python needs (the slave class's ``requirements``)

and everything in ``<stage>`` ends up in the FMU's ``resources/``. The script gets a unique module name
because all pythonfmu FMUs in one process share ``sys.modules`` (two scripts called ``fmu`` would collide).

The script is a one-line import, not the class's source, because pythonfmu 0.7 compiles and runs the
script's source again at every ``fmi2Instantiate`` (to find the class): for the class's own module that
cost 2-3 ms per instance; the class itself is imported once per process, with the package it lives in.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import importlib.metadata
import importlib.util
import json
import logging
import os
import platform
import shutil
import sys
import tempfile
import tomllib
import zipfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from nmtf_controller import library
from nmtf_controller.library import cache_dir
from nmtf_controller.manifest import manifest_of

from ..results import write_bytes
from . import archive, native_loader
from .fmu_docs import fmu_documentation
from .native_loader import add_native_loader

_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo", "_compiled")


@dataclass(frozen=True)
class FmuSpec:
    """How to build one FMU: its script (``<package>/<script>``), staged module name and shipped packages."""

    key: str
    package: str
    class_name: str
    module: str
    ships: tuple[str, ...]
    script: str = "fmu.py"
    readme: str = "readme.md"
    ships_nmtf_plus: bool = False  # also ship NMTF+'s compiled problem (where CasADi can make it here)

    def package_dir(self, name: str | None = None) -> Path:
        """Folder of an importable package (default: the one holding the script), found without importing it."""
        name = name or self.package
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            raise FileNotFoundError(f"package {name!r} (needed by the {self.key} FMU) is not importable")
        return Path(next(iter(spec.submodule_search_locations)))


FMUS: dict[str, FmuSpec] = {
    s.key: s
    for s in (
        FmuSpec("plant", "puma_plant", "PumaPlant", "puma_plant_fmu", ("puma_plant", "nmtf_fmi")),
        FmuSpec("controller", "nmtf_controller", "NmtfController", "nmtf_controller_fmu",
                ("puma_plant", "nmtf_controller", "nmtf_fmi"), ships_nmtf_plus=True),
    )
}


def fmu_filename(key: str) -> str:
    """The file name ``build_fmus`` gives an FMU: ``<class_name>.fmu``."""
    return f"{FMUS[key].class_name}.fmu"


def build_fmus(out_dir: Path, which: Iterable[str] = ("plant",)) -> list[Path]:
    """Build the FMUs named in ``which`` (keys of :data:`FMUS`) into ``out_dir``; return the ``.fmu`` paths.

    Raises ``ValueError`` for an unknown key.
    """
    specs = [_spec(key) for key in which]
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"output path {out_dir} exists and is not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    return [build_one(spec, out_dir) for spec in specs]


def _spec(key: str) -> FmuSpec:
    if key not in FMUS:
        raise ValueError(f"unknown FMU {key!r}; known: {', '.join(FMUS)}")
    return FMUS[key]


def cached_fmus(which: Iterable[str] = ("plant", "controller"), root: Path | None = None) -> dict[str, Path]:
    """The FMUs named in ``which``, built once per digest of what they ship and of the machine they are built
    for (:func:`build_digest`), and kept in ``root`` (default ``<cache>/fmus``, the cache being
    ``$PUMA_NMTF_CACHE`` or ``~/.cache/puma-nmtf``): key -> ``.fmu`` path. A change to any shipped file, to the
    build code or to the Python that builds (the native loader embeds its paths) builds afresh."""

    root = Path(root) if root is not None else cache_dir() / "fmus"
    out = {}
    for key in which:
        spec = _spec(key)
        folder = root / f"{spec.class_name}-{build_digest(spec)[:20]}"
        fmu = folder / fmu_filename(key)
        if fmu.is_file() and fmu_problem(fmu):  # damaged in the cache: built again
            shutil.rmtree(folder, ignore_errors=True)
        if not fmu.is_file():
            root.mkdir(parents=True, exist_ok=True)
            staging = Path(tempfile.mkdtemp(prefix=f".{spec.key}-", dir=root))
            try:
                build_one(spec, staging)
                with contextlib.suppress(OSError):  # another process put it there first: use theirs
                    os.replace(staging, folder)
            finally:
                shutil.rmtree(staging, ignore_errors=True)
        out[key] = fmu
    return out


def build_digest(spec: FmuSpec) -> str:
    """sha256 of everything a built FMU depends on: the files of the packages it ships, this build code and the
    native loader's source, pythonfmu's version, the building Python (executable, version) and
    machine, and NMTF+'s compiled problem where one would be shipped."""

    h = hashlib.sha256()
    for name in spec.ships:
        root = spec.package_dir(name)
        for path in sorted(root.rglob("*")):
            rel = path.relative_to(root)
            if path.is_file() and not {"__pycache__", "_compiled"} & set(rel.parts) and path.suffix != ".pyc":
                h.update(f"{name}/{rel}".encode())
                h.update(path.read_bytes())
    loader = Path(native_loader.__file__)
    for path in (Path(__file__), loader, loader.with_name("loader.c"), loader.with_name("python_probe.py"),
                 loader.with_name("archive.py"), loader.with_name("fmu_docs.py")):
        h.update(path.read_bytes())
    h.update("|".join((importlib.metadata.version("pythonfmu"), sys.executable, sys.version, platform.machine(),
                       native_loader.unavailable() or "")).encode())
    if spec.ships_nmtf_plus and importlib.util.find_spec("casadi") is not None:
        libs = [library.find_library(compile_missing=False, drive=drive) for drive in (False, True)]
        h.update(repr([(lib.name, manifest_of(lib).read_text(encoding="utf-8")) if lib else "none"
                       for lib in libs]).encode())  # what is shipped (not the CasADi here: any one loads it)
    return h.hexdigest()


def build_one(spec: FmuSpec, out_dir: Path) -> Path:
    """Stage and build one FMU into ``out_dir`` (named ``<class_name>.fmu``)."""
    from pythonfmu import FmuBuilder  # imported here: `nmtf --help` should not pay for it


    with tempfile.TemporaryDirectory(prefix=f"nmtf_{spec.key}_") as tmp:
        stage = Path(tmp)
        script = _stage(spec, stage)
        (stage / "out").mkdir()
        with _restored_imports(stage):
            built = Path(FmuBuilder.build_FMU(
                script,
                dest=stage / "out" / fmu_filename(spec.key),
                project_files=[*(stage / name for name in spec.ships), stage / "requirements.txt"],
                documentation_folder=_documentation(spec, stage),
            ))
        archive.finish(built)  # linux64 only, a GUID from the content, our generation tool and copyright
        _add_native_loader(built, spec.class_name)
        problem = fmu_problem(built)
        if problem:
            raise RuntimeError(f"building {fmu_filename(spec.key)} gave a damaged archive: {problem}")
        # whole or not at all: a full disk leaves the earlier FMU (or none), never a truncated one (issue 32 D2)
        return write_bytes(out_dir / fmu_filename(spec.key), built.read_bytes())


def fmu_problem(fmu: Path) -> str | None:
    """Why ``fmu`` is not a whole FMU archive (a zip whose members all read back with their CRC), or None."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            bad = zf.testzip()
            if "modelDescription.xml" not in zf.namelist():
                return f"{fmu} has no modelDescription.xml"
    except (OSError, zipfile.BadZipFile) as exc:
        return f"{fmu} is not a whole FMU archive ({exc}); build it again with 'nmtf build-fmus'"
    return f"{fmu}: its member {bad} is damaged; build it again with 'nmtf build-fmus'" if bad else None


def _add_native_loader(fmu: Path, model_identifier: str) -> None:
    """Make the FMU loadable by non-Python hosts on this machine (see :mod:`.native_loader`); warn if not."""

    why = add_native_loader(fmu, model_identifier)
    if why is not None:
        logging.getLogger(__name__).warning("%s: no native loader (%s); a C/C++ host needs LD_PRELOAD, see "
                                            "docs/fmus.md, 'The native loader'", fmu.name, why)


_SCRIPT = '''"""{cls} FMU entry point, written by orchestrator.export.build: the class is {module}.{cls}.

pythonfmu 0.7 runs this file again at every fmi2Instantiate (to find the class) and then releases one
reference to this module's namespace that it never took (a Py_DECREF of PyModule_GetDict's borrowed
reference): each run hands one back, or the namespace would be freed under the class after a few instances.
"""

from {module} import {cls}

globals().setdefault("_pythonfmu_instantiations", []).append(globals())

__all__ = ["{cls}"]
'''


def _stage(spec: FmuSpec, stage: Path) -> Path:
    script = stage / f"{spec.module}.py"
    module = f"{spec.package}.{Path(spec.script).stem}"
    script.write_text(_SCRIPT.format(cls=spec.class_name, module=module), encoding="utf-8")
    for name in spec.ships:
        shutil.copytree(spec.package_dir(name), stage / name, ignore=_IGNORE)
    slave = getattr(importlib.import_module(module), spec.class_name)
    (stage / "requirements.txt").write_text(slave.requirements_text(), encoding="utf-8")  # -> resources/
    for data in stage.glob("*/*.toml"):  # the same data as JSON, for a host Python without tomllib (3.10)
        data.with_suffix(".json").write_text(json.dumps(tomllib.loads(data.read_text(encoding="utf-8")), indent=1),
                                             encoding="utf-8")
    if spec.ships_nmtf_plus:
        _stage_nmtf_plus(stage / spec.package)
    return script


def _stage_nmtf_plus(package: Path) -> None:
    """Put NMTF+'s compiled problems (``nmtf_controller.library``: the rigid arm's, and the variant whose model knows a
    drive's friction and armature) into the staged package's ``_compiled/``.

    They are compiled here once per machine and cached, and serve a host with any CasADi (``library``'s docstring says
    why); without CasADi (silently) or a C compiler (with a warning) the FMU ships without them, and a host
    compiles one on first use of law = 1 (or runs the uncompiled problem), which the FMU logs.
    """
    if importlib.util.find_spec("casadi") is None:
        return  # no NMTF+ here (nothing to say to a user of the paper's law); a host with casadi compiles it

    for drive in (False, True):
        what = "NMTF+'s problem" + (" with a drive's friction and armature" if drive else "")
        lib, why = library.locate_library(compile_missing=False, drive=drive)
        if lib is None:
            if library.c_compiler() is not None:  # said only where it will be tried
                logging.getLogger(__name__).warning("%s; compiling %s for this machine, once (20-45 s; cached in "
                                                    "%s)", why, what, library.cache_dir())
            lib, why = library.locate_library(drive=drive)
        if lib is None:
            logging.getLogger(__name__).warning("NmtfController.fmu ships no compiled %s: %s", what, why)
            return
        target = package / library.COMPILED_DIR.name
        target.mkdir(exist_ok=True)
        shutil.copy2(lib, target / lib.name)  # verified by find_library; its manifest lets the FMU verify it again
        shutil.copy2(manifest_of(lib), target / manifest_of(lib).name)


def _documentation(spec: FmuSpec, stage: Path) -> Path | None:
    """The FMU's ``documentation/``: its package's readme with the variable table rendered from the class."""
    readme = spec.package_dir() / spec.readme
    if not readme.is_file():
        return None
    doc = stage / "_documentation"  # inside the stage, but not shipped in resources/
    doc.mkdir()
    text = fmu_documentation(readme.read_text(encoding="utf-8"), spec.package)
    (doc / readme.name).write_text(text, encoding="utf-8")
    return doc


@contextlib.contextmanager
def _restored_imports(stage: Path) -> Iterator[None]:
    """Undo what pythonfmu's build leaves behind: ``sys.path`` entries and modules imported from ``stage``.

    Otherwise a later ``import puma_plant`` in this process could resolve to the deleted staging copy.
    """
    path_before, modules_before = list(sys.path), set(sys.modules)
    try:
        yield
    finally:
        sys.path[:] = path_before
        roots = (str(stage), str(stage.resolve()))
        for name in set(sys.modules) - modules_before:
            file = getattr(sys.modules[name], "__file__", None) or ""
            if file.startswith(roots) or name in {s.module for s in FMUS.values()}:
                del sys.modules[name]
        importlib.invalidate_caches()
