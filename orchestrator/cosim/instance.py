"""One FMU instance of a co-simulation run on fmpy: its library from the cache, its value references, its log
(to the ``orchestrator.fmu`` logger), and the raw fmi2 calls of the hot loop on preallocated ctypes buffers."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Mapping
from ctypes import CFUNCTYPE, byref, c_double, c_int, c_size_t, c_uint, c_void_p, cast, sizeof
from pathlib import Path

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.logging import addLoggerProxy

from .fmu_cache import FmuCache

LOG = logging.getLogger("orchestrator.fmu")
_LEVELS = {0: logging.INFO, 1: logging.WARNING, 2: logging.WARNING, 3: logging.ERROR, 4: logging.CRITICAL}
STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
_RAW = CFUNCTYPE(c_int)  # a C function returning fmi2Status, arguments as given


class CoSimError(RuntimeError):
    """An FMU refused a call: names the FMU, the simulation time and the FMU's own logged reason."""


class FmuInstance:
    """One FMU instance of a run: its library from the cache, its value references and its log."""

    def __init__(self, label: str, path: Path, cache: FmuCache, peers: dict[str, FmuInstance] | None = None):
        self.label, self.path, self.cache = label, path, cache
        self.messages: list[tuple[int, str]] = []
        # fmpy's logger proxy is one per process: the last instance to register it gets every FMU's messages,
        # so each message goes to the instance it names (the instance name is the label)
        self.peers = peers if peers is not None else {}
        self.peers[label] = self
        self.unpacked = cache.unpacked(path)
        self._callbacks = fmi2CallbackFunctions()  # must outlive the instance
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        self.fmu: FMU2Slave | None = None

    def open(self) -> None:
        """Instantiate the FMU (or take back an idle instance), fmpy's logger proxy calling this run's log."""
        addLoggerProxy(byref(self._callbacks))  # fmpy's proxy now calls this run's _log, whatever callbacks an
        # instance reused from an earlier run was instantiated with
        self.fmu = self.cache.instance(self.unpacked, self.label, self._callbacks)

    def raw(self, name: str):
        """``name`` from the FMU's library as a bare C function returning int: the hot loop passes ctypes objects
        of the right types itself, which skips a conversion of every argument on every call (public ctypes: a
        prototype called on the function's address).

        Parameters
        ----------
        name : str
            An FMI function, e.g. "fmi2DoStep".

        Returns
        -------
        ctypes function
            Returning the int fmi2Status.
        """
        return _RAW(cast(getattr(self.fmu.dll, name), c_void_p).value)

    def _log(self, _env, name: bytes, status: int, _category, message: bytes) -> None:
        text = message.decode("utf-8", "replace")
        target = self.peers.get(name.decode("utf-8", "replace") if name else "", self)
        target.messages.append((status, text))
        LOG.log(_LEVELS.get(status, logging.ERROR), "%s: %s", target.label, text)

    def refs(self, names: list[str]) -> list[int]:
        """The value references of ``names``.

        Parameters
        ----------
        names : list of str
            Variable names.

        Returns
        -------
        list of int

        Raises
        ------
        CoSimError
            A name the FMU does not have.
        """
        vr = self.unpacked.vr
        missing = [n for n in names if n not in vr]
        if missing:
            raise CoSimError(f"{self.label} ({self.path.name}) has no variable {', '.join(missing)}")
        return [vr[n] for n in names]

    def set_values(self, values: Mapping[str, float | int | bool]) -> None:
        """Set parameters by name, batched per type.

        Parameters
        ----------
        values : Mapping of str to float, int or bool
            Name -> value, in the variables' units.

        Raises
        ------
        CoSimError
            A name the FMU does not have.
        FMICallException
            The FMU refused a value (fmpy: status Discard or worse).
        """
        by_type: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            kind = self.unpacked.types.get(name)
            if kind is None:
                raise CoSimError(f"{self.label} ({self.path.name}) has no variable {name}")
            if kind == "Enumeration":  # FMI 2.0 sets an Enumeration's value with fmi2SetInteger
                kind = "Integer"
            refs, vals = by_type.setdefault(kind, ([], []))
            refs.append(self.unpacked.vr[name])
            vals.append(value)
        for kind, (refs, vals) in by_type.items():
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean}[kind]
            setter(refs, vals)

    def reason(self) -> str:
        """The last message the FMU logged with status Discard or worse.

        Returns
        -------
        str
            "no message logged" where there is none.
        """
        errors = [m for s, m in self.messages if s >= 2]
        return errors[-1] if errors else "no message logged"

    def close(self) -> None:
        """Terminate the instance (a refusal ignored) and give it back to the cache."""
        with contextlib.suppress(FMICallException):
            self.fmu.terminate()
        self.cache.release(self.fmu, self.unpacked, self.label)


class Port:
    """Raw fmi2 calls on preallocated ctypes buffers: the hot loop's get/set, batched per FMU.

    fmpy's list API allocates ctypes arrays and logs on every call; here value references and buffers are
    made once, the library's functions are called without argument conversion, and the status is checked
    inline.
    """

    def __init__(self, f: FmuInstance, names: list[str], kind: str = "Real"):
        refs = f.refs(names)
        self.names, self.n, self.kind = list(names), c_size_t(len(refs)), kind
        self.ctype = c_double if kind == "Real" else c_int  # fmi2Integer and fmi2Boolean are C ints
        self.vr = (c_uint * len(refs))(*refs)
        self.values = (self.ctype * len(refs))()
        self.c = c_void_p(f.fmu.component)
        self._get, self._set = f.raw(f"fmi2Get{kind}"), f.raw(f"fmi2Set{kind}")

    def view(self, names: list[str]):
        """The values of ``names`` (consecutive in this port) as a ctypes array sharing this port's buffer.

        Parameters
        ----------
        names : list of str
            Consecutive names of this port.

        Returns
        -------
        ctypes array
            Of this port's type, len(names) long.

        Raises
        ------
        ValueError
            ``names`` not consecutive in this port.
        """
        i = self.names.index(names[0])
        if self.names[i:i + len(names)] != list(names):
            raise ValueError(f"{names} are not consecutive in {self.names}")
        return (self.ctype * len(names)).from_buffer(self.values, i * sizeof(self.ctype))

    def get(self):
        """Read the port's values into its buffer (one fmi2Get call).

        Returns
        -------
        ctypes array
            The buffer itself, overwritten by the next get.

        Raises
        ------
        FMICallException
            Status Discard or worse.
        """
        status = self._get(self.c, self.vr, self.n, self.values)
        if status > 1:
            raise FMICallException(f"fmi2Get{self.kind}", status)
        return self.values

    def set(self, values) -> None:
        """Write ``values`` to the port's variables (one fmi2Set call).

        Parameters
        ----------
        values : ctypes array
            Of the port's type, one per name, in its order.

        Raises
        ------
        FMICallException
            Status Discard or worse.
        """
        status = self._set(self.c, self.vr, self.n, values)
        if status > 1:
            raise FMICallException(f"fmi2Set{self.kind}", status)


def stepper(f: FmuInstance):
    """The instance's fmi2DoStep, called raw (the hot loop's one call per step).

    Parameters
    ----------
    f : FmuInstance
        The instance to step.

    Returns
    -------
    callable
        ``step(t, h)``: one doStep from t over h (s); raises FMICallException on fmi2Discard or worse.
    """
    do_step, c = f.raw("fmi2DoStep"), c_void_p(f.fmu.component)

    def step(t: float, h: float) -> None:
        status = do_step(c, c_double(t), c_double(h), 1)
        if status > 1:
            raise FMICallException("fmi2DoStep", status)

    return step


def initialise(f: FmuInstance, params: Mapping[str, float | int | bool]) -> None:
    """setupExperiment at t = 0, the parameters set in initialization mode, exitInitializationMode.

    Parameters
    ----------
    f : FmuInstance
        The instance to initialise.
    params : mapping of str to float, int or bool
        FMI name -> value, set between enter- and exitInitializationMode.
    """
    f.fmu.setupExperiment(startTime=0.0)
    f.fmu.enterInitializationMode()
    if params:
        f.set_values(params)
    f.fmu.exitInitializationMode()
