"""FMUs unpacked once and libraries kept loaded, owned by whoever runs: a CLI command, a sweep worker, a test.

Unpacking both FMUs and parsing their model descriptions costs about 10 ms a run here, loading a library about
1 ms; a process that runs many co-simulations (a sweep worker, ``nmtf paper``) makes one :class:`FmuCache` and
passes it to every :func:`.master.run`. A run given no cache makes its own and closes it.

A library is kept loaded between runs only where the FMU's binary says it may: our native loader exports
``nmtf_native_loader`` (its exit handler makes a pythonfmu library still loaded at process exit safe);
pythonfmu's own binary is unloaded after every run.
"""

from __future__ import annotations

import atexit
import multiprocessing.util
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

LOADER_MARKER = "nmtf_native_loader"  # exported by orchestrator/export/loader.c


@dataclass(frozen=True)
class Unpacked:
    """An FMU file unpacked, with what the master needs from its model description."""

    unzipdir: str
    guid: str
    model_identifier: str
    vr: dict[str, int]
    types: dict[str, str]


class FmuCache:
    """Unpacked copies of FMU files and loaded, not instantiated, FMU libraries.

    The copies are removed when the process that made them exits (also a pool worker, which leaves through
    ``os._exit``), not earlier: an FMU's Python code, once imported into the process, stays imported from its
    copy, and a later FMU that ships the same modules is checked against that copy (``nmtf_fmi.shipping``).
    """

    def __init__(self, reuse_instances: bool = True) -> None:
        self.reuse_instances = reuse_instances  # False: every run instantiates afresh and frees (a host that does)
        self._unpacked: dict[tuple, Unpacked] = {}  # the file's path and stat identity -> its copy
        self._idle: dict[tuple[str, str], list[tuple[FMU2Slave, Any]]] = {}  # (unzipdir, instance name) ->
        # instances waiting for the next run, with the callbacks they were instantiated with
        self._callbacks: dict[int, Any] = {}  # id(instance in use) -> its callbacks (they must outlive it)
        self._folder: Path | None = None

    def __reduce__(self):
        """A cache travels to another process (a spawned worker) empty: what it holds is this process's."""
        return (FmuCache, (self.reuse_instances,))

    def unpacked(self, path: Path) -> Unpacked:
        """The FMU at ``path`` unpacked and its model description read (and validated by fmpy), once.

        Keyed by the file's path, size, modification time (ns) and inode: a rebuilt or replaced FMU is unpacked
        again.

        Parameters
        ----------
        path : Path
            The .fmu file.

        Returns
        -------
        Unpacked
            Its copy's folder, GUID and model identifier, and each variable's value reference and type by name.

        Raises
        ------
        FileNotFoundError
            No file at ``path``.
        fmpy.model_description.ValidationError
            A model description that fails fmpy's schema validation.
        """
        path = Path(path).resolve()
        st = path.stat()
        key = (str(path), st.st_size, st.st_mtime_ns, st.st_ino)
        hit = self._unpacked.get(key)
        if hit is not None and os.path.isdir(hit.unzipdir):
            return hit
        unzipdir = extract(str(path), unzipdir=tempfile.mkdtemp(dir=self._own_folder()))
        md = read_model_description(unzipdir)
        hit = self._unpacked[key] = Unpacked(
            unzipdir=unzipdir, guid=md.guid, model_identifier=md.coSimulation.modelIdentifier,
            vr={v.name: v.valueReference for v in md.modelVariables},
            types={v.name: v.type for v in md.modelVariables})
        return hit

    def instance(self, u: Unpacked, label: str, callbacks: Any) -> FMU2Slave:
        """An instantiated FMU2Slave for ``u``: one an earlier run released, reset (``fmi2Reset``), or a new one
        instantiated with ``callbacks`` (fmpy's ``fmi2CallbackFunctions``, kept alive here with the instance).

        Resetting saves an FMU2Slave and a library load per run. (pythonfmu's ``fmi2Instantiate`` leaves about 1 kB
        behind every time; our native loader avoids that where a host frees and instantiates again: see
        ``orchestrator/export/loader.c``, ``Core``.)

        Parameters
        ----------
        u : Unpacked
            The FMU (:meth:`unpacked`).
        label : str
            The instance name ("plant", "controller").
        callbacks : fmi2CallbackFunctions
            For a new instance (a reused one keeps those it was instantiated with).

        Returns
        -------
        FMU2Slave
            Instantiated, not yet initialized.
        """
        idle = self._idle.get((u.unzipdir, label))
        if idle:
            fmu, kept = idle.pop()
            fmu.reset()
            self._callbacks[id(fmu)] = kept
            return fmu
        fmu = FMU2Slave(guid=u.guid, unzipDirectory=u.unzipdir, modelIdentifier=u.model_identifier,
                        instanceName=label)
        fmu.instantiate(callbacks=callbacks, loggingOn=True)
        self._callbacks[id(fmu)] = callbacks
        return fmu

    def release(self, fmu: FMU2Slave, u: Unpacked, label: str) -> None:
        """Take back ``fmu`` (terminated or not): kept instantiated for the next run where the FMU allows its
        library to stay loaded (and the cache reuses instances), else freed and its library unloaded.

        Parameters
        ----------
        fmu : FMU2Slave
            An instance :meth:`instance` gave.
        u : Unpacked
            Its FMU.
        label : str
            Its instance name.
        """
        callbacks = self._callbacks.pop(id(fmu), None)
        if self.reuse_instances and keeps_library(fmu):
            self._idle.setdefault((u.unzipdir, label), []).append((fmu, callbacks))
        else:
            fmu.freeInstance()  # and unload the library

    @property
    def idle_libraries(self) -> int:
        """Instances (with their libraries) loaded and waiting for the next run.

        Returns
        -------
        int
        """
        return sum(len(v) for v in self._idle.values())

    def scratch_folder(self) -> Path:
        """A folder of this cache's own, removed with its copies when the process that made it exits (where FMU
        files received as bytes can be written).

        Returns
        -------
        Path
            A new empty folder.
        """
        return Path(tempfile.mkdtemp(dir=self._own_folder()))

    def _own_folder(self) -> Path:
        if self._folder is None or not self._folder.is_dir():
            folder = self._folder = Path(tempfile.mkdtemp(prefix="nmtf-fmus-"))
            atexit.register(_remove, folder, os.getpid())
            multiprocessing.util.Finalize(None, _remove, args=(folder, os.getpid()), exitpriority=0)
        return self._folder


_DEFAULT: list[FmuCache] = []


def default_cache() -> FmuCache:
    """The cache of callers that do not manage one (``master.run(setup)``): one per process, made on first use.

    A loaded library that our native loader marks is never unloaded (see the module docstring), so every cache
    keeps its own copy loaded: make one per process and reuse it, rather than one per run.

    Returns
    -------
    FmuCache
    """
    if not _DEFAULT:
        _DEFAULT.append(FmuCache())
    return _DEFAULT[0]


def keeps_library(fmu: FMU2Slave) -> bool:
    """Does this FMU's loaded binary say that it may stay loaded until the process exits?

    Parameters
    ----------
    fmu : FMU2Slave
        An instance (its library loaded).

    Returns
    -------
    bool
        Whether the library exports ``nmtf_native_loader`` (:data:`LOADER_MARKER`).
    """
    return hasattr(fmu.dll, LOADER_MARKER)


def _remove(folder: Path, owner: int) -> None:
    """Remove a cache's copies in the process that made them only (a forked child inherits the hooks)."""
    if os.getpid() == owner:
        shutil.rmtree(folder, ignore_errors=True)
