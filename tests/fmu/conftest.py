"""Fixtures for the FMU tests: the session's FMUs (tests/conftest.py) extracted once, and a harness around
``fmpy.fmi2.FMU2Slave``."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from ctypes import byref
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.logging import addLoggerProxy
from fmpy.model_description import ModelDescription

_NAMES = {base: [f"{base}[{j}]" for j in (1, 2, 3)] for base in ("q", "qd", "u", "mode")}


class FmuHarness:
    """One FMU instance driven with FMU2Slave; the FMU's log messages are kept in ``messages``."""

    def __init__(self, unzipdir: Path, md: ModelDescription, instance_name: str, may_fail: bool = False):
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.types = {v.name: v.type for v in md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self._callbacks = fmi2CallbackFunctions()  # kept alive as long as the instance
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        addLoggerProxy(byref(self._callbacks))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
        self.freed = False
        self.instantiated = True
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception:  # fmpy: "Failed to instantiate model" (fmi2Instantiate returned NULL)
            self.instantiated, self.freed = False, True
            if not may_fail:
                raise

    def status_of(self, call: Callable[[], object]) -> int:
        """The FMI status of ``call`` (fmpy raises for fmi2Discard and worse; 0 if it returned)."""
        try:
            call()
        except FMICallException as exc:
            return exc.status
        return 0

    def _log(self, _env: object, _name: bytes, status: int, _category: bytes, message: bytes) -> None:
        self.messages.append((status, message.decode("utf-8")))

    def initialize(self, params: Mapping[str, float | int | bool] | None = None, start_time: float = 0.0) -> None:
        """setupExperiment, enterInitializationMode, set ``params`` (any type), exitInitializationMode."""
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        if params:
            self.set_any(params)
        self.fmu.exitInitializationMode()

    def set(self, values: Mapping[str, float]) -> None:
        """One batched setReal."""
        self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def set_any(self, values: Mapping[str, float | int | bool]) -> None:
        """Set variables of any type, one batched call per type (in the order the types first appear)."""
        batches: dict[str, tuple[list[int], list[float | int | bool]]] = {}
        for name, value in values.items():
            refs, vals = batches.setdefault(self.types[name], ([], []))
            refs.append(self.vr[name])
            vals.append(value)
        setters = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
                   "String": self.fmu.setString}
        for kind, (refs, vals) in batches.items():
            setters[kind](refs, vals)

    def try_set_any(self, values: Mapping[str, float | int | bool]) -> int:
        """:meth:`set_any`, every batch attempted: the worst status (0 OK, 3 fmi2Error for a refused value)."""
        worst = 0
        for name, value in values.items():
            worst = max(worst, self.status_of(lambda n=name, v=value: self.set_any({n: v})))
        return worst

    def get(self, names: Sequence[str]) -> list[float]:
        """One batched getReal."""
        return self.fmu.getReal([self.vr[n] for n in names])

    def closed_loop(self, ctrl: FmuHarness, k0: int, n: int, h: float = 1e-3) -> list[tuple[list, list, list]]:
        """This plant and ``ctrl`` over samples k0 .. k0 + n - 1, Gauss-Seidel as orchestrator.cosim.master:
        y(t_k) -> controller.doStep -> u -> plant.doStep. Per sample: (q, qd), u, mode."""
        y_names, u_names = [*_NAMES["q"], *_NAMES["qd"]], _NAMES["u"]
        rows = []
        for k in range(k0, k0 + n):
            y = self.get(y_names)
            ctrl.set(dict(zip(y_names, y, strict=True)))
            ctrl.fmu.doStep(k * h, h)
            u = ctrl.get(u_names)
            self.set(dict(zip(u_names, u, strict=True)))
            self.fmu.doStep(k * h, h)
            rows.append((y, u, ctrl.fmu.getInteger([ctrl.vr[m] for m in _NAMES["mode"]])))
        return rows

    def logged(self, status: int) -> list[str]:
        """Messages logged with exactly ``status``."""
        return [m for s, m in self.messages if s == status]

    def free(self) -> None:
        """Terminate (if possible) and free the instance."""
        if not self.freed:
            self.freed = True
            self.fmu.freeInstance()


@pytest.fixture(scope="session")
def plant_fmu(fmus: dict[str, Path]) -> Path:
    """The built PumaPlant.fmu (tests/conftest.py builds both once)."""
    return fmus["plant"]


@pytest.fixture(scope="session")
def plant_dir(plant_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """PumaPlant.fmu extracted once."""
    return Path(extract(str(plant_fmu), unzipdir=str(tmp_path_factory.mktemp("plant"))))


@pytest.fixture(scope="session")
def plant_md(plant_dir: Path) -> ModelDescription:
    """PumaPlant's model description as fmpy reads it."""
    return read_model_description(str(plant_dir))


@pytest.fixture
def make_fmu() -> Iterator[Callable[[Path, ModelDescription, str], FmuHarness]]:
    """Factory of instantiated (not yet initialized) FMU instances, all freed after the test."""
    made: list[FmuHarness] = []

    def make(unzipdir: Path, md: ModelDescription, name: str, may_fail: bool = False) -> FmuHarness:
        h = FmuHarness(unzipdir, md, f"{name}{len(made)}", may_fail)
        made.append(h)
        return h

    yield make
    for h in made:
        h.free()


@pytest.fixture
def make_plant(make_fmu: Callable[..., FmuHarness], plant_dir: Path,
               plant_md: ModelDescription) -> Callable[[], FmuHarness]:
    """Factory of instantiated (not yet initialized) PumaPlant instances."""
    return lambda: make_fmu(plant_dir, plant_md, "plant")


@pytest.fixture(scope="session")
def controller_fmu(fmus: dict[str, Path]) -> Path:
    """The built NmtfController.fmu."""
    return fmus["controller"]


@pytest.fixture(scope="session")
def controller_dir(controller_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """NmtfController.fmu extracted once."""
    return Path(extract(str(controller_fmu), unzipdir=str(tmp_path_factory.mktemp("controller"))))


@pytest.fixture(scope="session")
def controller_md(controller_dir: Path) -> ModelDescription:
    """NmtfController's model description as fmpy reads it."""
    return read_model_description(str(controller_dir))


@pytest.fixture
def make_controller(make_fmu: Callable[..., FmuHarness], controller_dir: Path,
                    controller_md: ModelDescription) -> Callable[[], FmuHarness]:
    """Factory of instantiated (not yet initialized) NmtfController instances."""
    return lambda: make_fmu(controller_dir, controller_md, "controller")
