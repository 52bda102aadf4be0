"""``TableSlave``: a pythonfmu ``Fmi2Slave`` driven by a variable table, with complete and exact FMU state.

A subclass declares, as class attributes:

- ``variables``: the :class:`~nmtf_fmi.variables.Variable` table (registered in table order);
- ``state_attributes``: every instance attribute that is state (parameters, inputs, the integrator state,
  logged-once flags, ...). Get/set/serialize FMU state saves exactly these, plus the base class's own;
- ``derived_attributes``: caches and constants rebuilt by :meth:`state_restored`; not saved;
- ``shipped_modules``: packages (and the script module) whose imported copy must be the shipped one;
- ``capabilities``: CoSimulation attributes for the model description;

and implements :meth:`step` (the communication step) and :meth:`initialize` (exit of initialization mode).
The subclass ``__init__`` calls ``super().__init__(**kwargs)`` first and ``self.register_table()`` last.
An instance attribute that is in none of the lists makes :meth:`to_xml` (the build) fail, and
``fmi2GetFMUstate`` log an error, so hidden state cannot be forgotten silently.

pythonfmu 0.7 status mapping (its C++ wrapper, read and checked by experiment): ``do_step`` returning False
is fmi2Discard; return values of every other callback are ignored (fmi2OK); any exception is fmi2Fatal
with the text "unknown error", *and* the wrapper then drops a reference to the slave class, the instance
and its log queue, so a few exceptions later the process segfaults. Hence nothing here raises out of a
callback, not even ``KeyboardInterrupt`` (a Ctrl-C that lands inside a callback of a long-lived host, a Jupyter
kernel say, is logged as ``INTERRUPTED`` and the call refused; ``orchestrator.cosim.master`` raises it again once
the call has returned). A refused value (bad parameter, output written, fixed parameter changed after initialization,
unreadable FMU state) is logged as an error naming the variable, is not stored, and stays *pending*: every
doStep is refused with the reason until the variable is set to an acceptable value (or fmi2Reset).
The statuses a host sees are set by the native loader (``orchestrator/export/loader.c``), which owns the
logger: a call during which an error was logged returns fmi2Error (the set that was refused, the
exitInitializationMode and every doStep after it); a doStep refused with ``Fmi2Status.discard`` (too much work
for one step) returns fmi2Discard.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import sys
from abc import abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar
from xml.etree.ElementTree import Element, SubElement

import pythonfmu
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, ScalarVariable, String

from .description import complete_model_description, insert_in_schema_order
from .shipping import shipped_code_problem
from .state import dump_state, load_state
from .variables import Causality, Scalar, Variability, Variable, bounds_problem, declared_problem, expand

_TYPES: dict[str, type[ScalarVariable]] = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CONVERT: dict[str, Callable[[Any], Any]] = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
_UNREADABLE: dict[str, Any] = {"Real": math.nan, "Integer": 0, "Boolean": False, "String": ""}
_BASE_STATE = ("_initialized", "_time", "_logged", "_pending", "_terminated")
TIME_TOLERANCE = 1e-9  # relative: a communication point this close before the FMU's time is its time (rounding)
MIN_PYTHON = (3, 10)  # also orchestrator/export/python_probe.py, which checks it before anything of ours runs
INTERRUPTED = "interrupted (KeyboardInterrupt)"  # in the logged refusal: a master may raise the interrupt again


class TableSlave(Fmi2Slave):
    """Base class for our FMUs; see the module docstring for what a subclass declares."""

    variables: ClassVar[tuple[Variable, ...]] = ()
    log_categories: ClassVar[dict[str, str]] = {  # FMI 2.0's standard categories (section 2.2.4) that we log under
        "logEvents": "Events and information (fmi2OK): initialization, hand-offs, plans, faults starting and ending.",
        "logStatusWarning": "Log messages with fmi2Warning status.",
        "logStatusDiscard": "Log messages with fmi2Discard status (a refused step).",
        "logStatusError": "Log messages with fmi2Error status.",
        "logStatusFatal": "Log messages with fmi2Fatal status.",
        "logAll": "All messages (a filter: every category above).",
    }
    state_attributes: ClassVar[tuple[str, ...]] = ()
    derived_attributes: ClassVar[tuple[str, ...]] = ()
    state_classes: ClassVar[tuple[type, ...]] = ()  # classes allowed inside a serialized state
    shipped_modules: ClassVar[tuple[str, ...]] = ()
    requirements: ClassVar[tuple[str, ...]] = ("numpy>=1.22",)  # what the host's Python needs (pythonfmu is shipped)
    optional_requirements: ClassVar[tuple[tuple[str, str], ...]] = ()  # (requirement, what it is needed for)
    capabilities: ClassVar[dict[str, bool]] = {
        "canHandleVariableCommunicationStepSize": True,
        "canGetAndSetFMUstate": True,
        "canSerializeFMUstate": True,
    }

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        _drop_repeated_path(self.resources)
        self._initialized = False
        self._terminated = False  # fmi2Terminate was called: doStep refuses until fmi2Reset
        self._time = 0.0
        self._logged: set[str] = set()
        self._pending: dict[str, str] = {}  # refused values: key (FMI name) -> message
        self._scalars: tuple[Scalar, ...] = tuple(expand(self.variables))
        self._getters: dict[str, dict[int, Callable[[], Any]]] = {t: {} for t in _TYPES}  # type -> vr -> getter
        self._setters: dict[str, dict[int, Callable[[Any], None]]] = {t: {} for t in _TYPES}
        self._real_get, self._real_set = self._getters["Real"], self._setters["Real"]
        self._elements: dict[int, tuple[str, int, bool]] = {}  # Real vr -> (attr, element, is an input) if plain
        self._plans: dict[tuple[tuple[int, ...], bool], tuple[tuple[str, int, int], ...] | None] = {}
        self._refusal: str | None = None
        self._wrapped = False  # pythonfmu's C++ wrapper delivers this instance's log queue (see log)
        self._sent: list[Any] = []  # LogMsg objects logged, until their leaked references are released
        self._own = frozenset(vars(self)) | {"_own"}

    # ---- registration ------------------------------------------------------------------------------------

    def register_table(self) -> None:
        """Register every scalar of ``variables``; call at the end of the subclass ``__init__``."""
        for s in self._scalars:
            row = s.row
            if row.start is not None:
                self._store(s)(row.start if s.index is None or not _is_seq(row.start) else row.start[s.index])
            getter, setter = self._getter(s), self._setter(s)
            var = _TYPES[row.type](s.name, causality=row.causality, variability=row.variability,
                                   initial=row.fmi_initial, description=s.description, getter=getter, setter=setter)
            self.register_variable(var, nested=False)
            self._getters[row.type][var.value_reference] = getter
            self._setters[row.type][var.value_reference] = setter
            if row.type == "Real" and row.attr is not None and row.get is None and s.element is not None:
                self._elements[var.value_reference] = (row.attr, s.element, row.causality == Causality.input)
        try:
            package = type(self).__module__.partition(".")[0]  # the class's package, or the FMU script itself
            self._refusal = shipped_code_problem(self.resources, (*self.shipped_modules, package))
        except BaseException as exc:
            self._caught(exc)
            self._refusal = f"cannot compare the imported code with the shipped code: {type(exc).__name__}: {exc}"
        if self._refusal is not None:
            self.log(self._refusal, Fmi2Status.error)

    def _getter(self, s: Scalar) -> Callable[[], Any]:
        row, k = s.row, s.position
        if row.get is not None:
            return lambda: row.get(self, k)
        attr, k = row.attr, s.element
        if k is None:
            return lambda: getattr(self, attr)
        return lambda: getattr(self, attr)[k]

    def _store(self, s: Scalar) -> Callable[[Any], None]:
        attr, k = s.row.attr, s.element
        if k is None:
            return lambda v: setattr(self, attr, v)

        def store(v: Any) -> None:
            getattr(self, attr)[k] = v

        return store

    def _setter(self, s: Scalar) -> Callable[[Any], None]:
        row = s.row
        if row.causality not in (Causality.input, Causality.parameter) or row.variability == Variability.constant:
            return lambda v: self.reject(s.name, f"{s.name} = {v!r} refused: {s.name} is {row.causality.name} "
                                         "and cannot be set")
        store = self._store(s)
        if row.causality == Causality.input:
            return store  # inputs are checked where they are used (doStep), not here: the hot path

        def set_parameter(v: Any) -> None:
            try:
                if self._initialized and _same(v, self._get(s)):
                    return  # set again to the value it has: nothing changes (hosts re-apply parameter sets)
                problem = self._parameter_problem(s, v)
                if problem:
                    self.reject(s.name, f"{s.name} = {v!r} refused: {problem}; it keeps its value {self._get(s)!r}")
                    return
                store(v)
                self._pending.pop(s.name, None)
                if row.on_set is not None:
                    row.on_set(self)
            except BaseException as exc:  # never let an exception reach pythonfmu (see the module docstring)
                self._caught(exc)
                self.reject(s.name, f"setting {s.name} = {v!r} failed: {type(exc).__name__}: {exc}")

        return set_parameter

    def _parameter_problem(self, s: Scalar, v: Any) -> str | None:
        if s.row.variability == Variability.fixed and self._initialized:
            return "a fixed parameter cannot be changed after initialization"
        return bounds_problem(s, v) or (s.row.check(self, s.position, v) if s.row.check else None)

    def _get(self, s: Scalar) -> Any:
        return self._getter(s)()

    # ---- fast batched access (pythonfmu loops over vrs in Python; this skips its per-variable checks) -----

    # Every callback's body is one try from its first line: a Ctrl-C can land on any line, and one outside the
    # try would reach pythonfmu as fmi2Fatal (see the module docstring).

    def get_real(self, vrs: list[int]) -> list[float]:
        """Values of Real variables ``vrs`` (NaN, with an error logged, for anything unreadable)."""
        try:
            plan = self._plan(vrs, False)
            if plan is not None:
                if len(plan) == 1:
                    attr, a, b = plan[0]
                    return list(getattr(self, attr)[a:b])  # a list: pythonfmu reads it with PyList_GetItem
                out: list[float] = []
                for attr, a, b in plan:
                    out += getattr(self, attr)[a:b]
                return out
            get = self._real_get
            return [get[vr]() for vr in vrs]
        except BaseException as exc:
            self._caught(exc)  # the general path says what is wrong
            return [self._get_one("Real", vr) for vr in vrs]

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        """Set Real variables ``vrs`` to ``values`` (an unknown reference is refused, see :meth:`reject`)."""
        try:
            plan = self._plan(vrs, True)
            if plan is not None and len(values) == len(vrs):
                i = 0
                for attr, a, b in plan:
                    getattr(self, attr)[a:b] = values[i:i + b - a]
                    i += b - a
                return
        except BaseException as exc:
            self._caught(exc)  # the general path refuses what cannot be stored, naming it
        self._set_many("Real", vrs, values)

    def _plan(self, vrs: list[int], inputs: bool) -> tuple[tuple[str, int, int], ...] | None:
        """``vrs`` as runs (attr, start, stop) of consecutive elements of list attributes, if every one is a
        plain element (an input, for ``inputs``): the hot path's get/set becomes a slice or two. Else None.
        Plans are remembered per request (a host asks for the same few sets of references every step)."""
        key = (tuple(vrs), inputs)
        try:
            return self._plans[key]
        except KeyError:
            pass
        runs: list[tuple[str, int, int]] | None = []
        for vr in key[0]:
            element = self._elements.get(vr)
            if element is None or (inputs and not element[2]):
                runs = None
                break
            attr, k, _ = element
            if runs and runs[-1][0] == attr and runs[-1][2] == k:
                runs[-1] = (attr, runs[-1][1], k + 1)
            else:
                runs.append((attr, k, k + 1))
        plan = None if not runs else tuple(runs)
        if len(self._plans) < 64:  # a host that asks for ever new sets gets the general path, not a growing cache
            self._plans[key] = plan
        return plan

    def get_integer(self, vrs: list[int]) -> list[int]:
        """Values of Integer variables ``vrs`` (0, with an error logged, for anything unreadable)."""
        try:
            get = self._getters["Integer"]
            return [int(get[vr]()) for vr in vrs]
        except BaseException as exc:
            self._caught(exc)
            return [self._get_one("Integer", vr) for vr in vrs]

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        """Set Integer variables."""
        self._set_many("Integer", vrs, values)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        """Values of Boolean variables ``vrs``."""
        try:
            return [self._get_one("Boolean", vr) for vr in vrs]
        except BaseException as exc:
            self._caught(exc)
            return [False] * len(vrs)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        """Set Boolean variables."""
        self._set_many("Boolean", vrs, values)

    def get_string(self, vrs: list[int]) -> list[str]:
        """Values of String variables ``vrs``."""
        return [self._get_one("String", vr) for vr in vrs]

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        """Set String variables."""
        self._set_many("String", vrs, values)

    def _get_one(self, kind: str, vr: int) -> Any:
        convert = _CONVERT[kind]
        try:
            return convert(self._getters[kind][vr]())
        except KeyError:
            self.log(f"get{kind}: value reference {vr} is no {kind} variable of this FMU", Fmi2Status.error)
        except BaseException as exc:
            self._caught(exc)
            self.log(f"get{kind} of {self.vars[vr].name} failed: {type(exc).__name__}: {exc}", Fmi2Status.error)
        return _UNREADABLE[kind]

    def _set_many(self, kind: str, vrs: list[int], values: list[Any]) -> None:
        try:
            self._set_each(kind, vrs, values)
        except BaseException as exc:
            self._caught(exc)

    def _set_each(self, kind: str, vrs: list[int], values: list[Any]) -> None:
        put = self._setters[kind]
        for vr, v in zip(vrs, values, strict=False):
            setter = put.get(vr)
            if setter is None:
                self.reject(f"vr {vr}", f"set{kind}: value reference {vr} is no {kind} variable of this FMU")
                continue
            try:
                setter(v)
            except BaseException as exc:
                self._caught(exc)
                name = self.vars[vr].name
                self.reject(name, f"set{kind} of {name} failed: {type(exc).__name__}: {exc}")

    # ---- lifecycle -----------------------------------------------------------------------------------------

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        """Remember the start time."""
        self._time = float(start_time)

    def enter_initialization_mode(self) -> None:
        """Log again if the imported code is not the shipped code (doStep will refuse); refuse the call out of
        order (after initialization), which would otherwise restart the FMU without a reset."""
        if self._refusal is not None:
            self.log(self._refusal, Fmi2Status.error)
        if self._initialized:
            self.reject("enterInitializationMode", "enterInitializationMode after initialization is out of order "
                        "(FMI 2.0: only after instantiate or fmi2Reset); the state is kept and every doStep is "
                        "refused: call fmi2Reset")

    def exit_initialization_mode(self) -> None:
        """Run :meth:`initialize` unless a value was refused; problems are logged and make doStep refuse."""
        if self._refusal is not None or self._pending:
            self.log(f"initialization refused: {self._why_not()}", Fmi2Status.error)
            return
        try:
            self.initialize()
        except BaseException as exc:
            self._caught(exc)
            self.log(f"initialization failed: {type(exc).__name__}: {exc}; call fmi2Reset", Fmi2Status.error)
            return
        self._initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Validate the step, run :meth:`step`; False (fmi2Discard) with a logged reason if refused."""
        try:
            if self._sent:
                self._release_delivered()
            return self._do_step(current_time, step_size)
        except BaseException as exc:  # an interrupt outside the step itself (the step's own is handled there)
            self._caught(exc)
            return False

    def _do_step(self, current_time: float, step_size: float) -> bool:
        if not 0.0 < step_size < math.inf:  # also False for NaN
            return self.refuse(f"communication step size must be finite and > 0 s, got {step_size!r} s "
                               f"at t = {current_time!r} s; step refused, state unchanged")
        if not -math.inf < current_time < math.inf:
            return self.refuse(f"doStep's current communication point must be finite, got t = {current_time!r} s; "
                               "step refused, state unchanged")
        if current_time < self._time - TIME_TOLERANCE * max(1.0, abs(self._time)):
            return self.refuse(f"doStep at t = {current_time!r} s goes back in time: the FMU is at t = "
                               f"{self._time!r} s (restore an earlier FMU state with fmi2SetFMUstate, or fmi2Reset, "
                               "to go back); step refused, state unchanged")
        if self._pending or not self._initialized or self._terminated or self._refusal is not None:
            return self.refuse(f"doStep at t = {current_time!r} s refused: {self._why_not()}")
        try:
            ok = self.step(current_time, step_size)
        except BaseException as exc:
            self._caught(exc)
            if isinstance(exc, KeyboardInterrupt):
                return self.refuse(f"doStep at t = {current_time!r} s {INTERRUPTED}: the step was abandoned, the "
                                   "state is that of the step's start")
            return self.refuse(f"doStep at t = {current_time!r} s failed: {type(exc).__name__}: {exc}")
        if ok:
            self._time = current_time + step_size
        return ok

    def terminate(self) -> None:
        """fmi2Terminate: the outputs stay readable; every later doStep is refused until fmi2Reset."""
        self._terminated = True
        self._release_delivered()

    def _why_not(self) -> str:
        if self._refusal is not None:
            return self._refusal
        if self._terminated:
            return "the FMU was terminated (fmi2Terminate); call fmi2Reset to run it again"
        if self._pending:
            return "; ".join(self._pending.values())
        return "the FMU is not initialized (exitInitializationMode did not complete; see the log)"

    @abstractmethod
    def initialize(self) -> None:
        """Build the run-time state from the parameters (called on exitInitializationMode)."""

    @abstractmethod
    def step(self, current_time: float, step_size: float) -> bool:
        """Advance from ``current_time`` by ``step_size`` (> 0, finite) s; return False to refuse."""

    def state_restored(self) -> None:
        """Rebuild ``derived_attributes`` after an FMU state was set; override if there are any."""

    # ---- logging helpers -----------------------------------------------------------------------------------

    def _caught(self, exc: BaseException) -> None:
        """An interrupt caught inside a callback is not lost: it stays pending, so the next doStep is refused
        with ``INTERRUPTED`` (a master raises it again) until fmi2Reset."""
        if isinstance(exc, KeyboardInterrupt) and "interrupt" not in self._pending:
            self.reject("interrupt", f"{INTERRUPTED} inside a call at t = {self._time!r} s; every doStep is "
                        "refused until fmi2Reset")

    def refuse(self, message: str, status: Fmi2Status = Fmi2Status.error) -> bool:
        """Log ``message`` and return False. With the native loader the step's status is what was logged: an
        error (the default) is fmi2Error; ``Fmi2Status.discard`` is fmi2Discard, for a step that a shorter one
        would replace (pythonfmu alone returns fmi2Discard for both)."""
        self.log(message, status)
        return False

    def reject(self, key: str, message: str) -> None:
        """Log ``message`` as an error and keep it pending under ``key`` (doStep refuses until it is cleared)."""
        self._pending[key] = message
        self.log(message, Fmi2Status.error)

    def log(self, msg: str, status: Fmi2Status = Fmi2Status.ok, category: str | None = None,
            debug: bool | None = None) -> None:
        """pythonfmu's log, without its leak: pythonfmu 0.7's C++ ``clearLogBuffer`` takes a reference to each
        delivered message's text and category (``PyObject_GetAttr``) and never releases it, so every logged
        message stayed in memory for good (about 300 B: all of the soak's growth). Once the wrapper has delivered
        a message (it is no longer in the queue), those two references are released here, on the next log, doStep
        or terminate. Only under that wrapper (it asks for the queue: ``_get_log_queue``) and that version."""
        self._release_delivered()
        if category is None:  # each message under the standard category of its status (fmi2OK: an event)
            category = "logEvents" if status == Fmi2Status.ok else f"logStatus{status.name.capitalize()}"
        super().log(msg, status, category, debug)
        if self._wrapped:
            self._sent.append(self.log_queue[-1])

    def _get_log_queue(self) -> list:
        self._wrapped = _WRAPPER_LEAKS_LOG_REFERENCES
        return super()._get_log_queue()

    def _release_delivered(self) -> None:
        if not self._sent:
            return
        queued = {id(m) for m in self.log_queue}
        kept = []
        for m in self._sent:
            if id(m) in queued:
                kept.append(m)
            else:
                _release(m.msg)
                _release(m.category)
        self._sent = kept

    def log_once(self, key: str, message: str, status: Fmi2Status = Fmi2Status.warning) -> None:
        """Log ``message`` the first time ``key`` is seen in this run (the set of keys is FMU state)."""
        if key not in self._logged:
            self._logged.add(key)
            self.log(message, status)

    # ---- FMU state -----------------------------------------------------------------------------------------

    def _state_names(self) -> tuple[str, ...]:
        return (*_BASE_STATE, *self.state_attributes)

    def unclassified_attributes(self) -> set[str]:
        """Instance attributes that are neither base-class, state nor derived: should be empty."""
        return set(vars(self)) - self._own - set(self._state_names()) - set(self.derived_attributes)

    def _get_fmu_state(self) -> bytes:
        """The state as bytes; on failure an error is logged and ``b""`` (which setFMUstate refuses) returned."""
        try:
            stray = self.unclassified_attributes()
            if stray:
                raise TypeError(f"attributes {sorted(stray)} are neither state_attributes nor derived_attributes")
            return dump_state(type(self).__qualname__, {n: getattr(self, n) for n in self._state_names()})
        except BaseException as exc:
            self._caught(exc)
            self.log(f"getFMUstate failed: {type(exc).__name__}: {exc}", Fmi2Status.error)
            return b""

    def _set_fmu_state(self, state: bytes) -> None:
        """Restore a state from :meth:`_get_fmu_state`; a bad one is refused (logged, pending)."""
        current = {n: getattr(self, n) for n in self._state_names()}
        try:
            values = load_state(state, type(self).__qualname__, self._state_names(), self.state_classes)
            for name, value in values.items():
                problem = _state_type_problem(name, current[name], value, self.state_classes)
                if problem:
                    raise TypeError(problem)
            for name, value in values.items():
                setattr(self, name, value)
            for sc in self._scalars:  # the parameters it restores must be values they could have been set to
                if sc.row.causality == Causality.parameter and sc.row.attr is not None:
                    why = declared_problem(sc, self._get(sc))
                    if why:
                        raise ValueError(f"{sc.name} = {self._get(sc)!r} in it {why}")
            self.state_restored()
        except BaseException as exc:
            self._caught(exc)
            for name, value in current.items():
                setattr(self, name, value)
            with contextlib.suppress(BaseException):
                self.state_restored()
            self.reject("FMU state", f"setFMUstate refused, state unchanged: {type(exc).__name__}: {exc}")

    @staticmethod
    def _fmu_state_to_bytes(state: bytes) -> bytes:
        return state if isinstance(state, bytes) else b""  # never raise here: there is no instance to log to

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> bytes:
        return state if isinstance(state, bytes) else b""

    # ---- model description -----------------------------------------------------------------------------------

    @classmethod
    def requirements_line(cls) -> str:
        """One sentence: what the host's Python needs (the model description's description says it too)."""
        optional = "".join(f"; {r} for {why}" for r, why in cls.optional_requirements)
        return (f"runs in CPython >= {MIN_PYTHON[0]}.{MIN_PYTHON[1]} with {', '.join(cls.requirements)}{optional} "
                "(resources/requirements.txt)")

    @classmethod
    def requirements_text(cls) -> str:
        """``resources/requirements.txt``: the required packages, one per line, the optional ones as comments."""
        lines = [f"# {cls.__name__} FMU: what the Python that runs it needs (CPython >= {MIN_PYTHON[0]}."
                 f"{MIN_PYTHON[1]}).", "# pip install -r requirements.txt", *cls.requirements]
        lines += [f"# optional, for {why}: {r}" for r, why in cls.optional_requirements]
        return "\n".join(lines) + "\n"

    def to_xml(self, model_options: dict[str, Any] | None = None) -> Element:
        """pythonfmu's model description completed with units, bounds and ModelStructure dependencies."""
        stray = self.unclassified_attributes()
        if stray:
            raise TypeError(f"{type(self).__name__}: attributes {sorted(stray)} are neither state_attributes "
                            "nor derived_attributes: declare them so that FMU state is complete")
        load_state(self._get_fmu_state(), type(self).__qualname__, self._state_names(), self.state_classes)
        root = super().to_xml({**self.capabilities, **(model_options or {})})
        root.set("description", f"{root.get('description', '')} [{self.requirements_line()}]".strip())
        annotations = Element("VendorAnnotations")
        tool = SubElement(annotations, "Tool", {"name": "puma-nmtf"})
        SubElement(tool, "Requirements", {"python": f">={MIN_PYTHON[0]}.{MIN_PYTHON[1]}",
                                          "packages": " ".join(self.requirements),
                                          "optional": " ".join(r for r, _ in self.optional_requirements),
                                          "file": "resources/requirements.txt"})
        insert_in_schema_order(root, annotations)
        starts = {s.name: self._get(s) for s in self._scalars if s.row.attr is not None and s.row.type == "Real"}
        return complete_model_description(root, self._scalars, starts)


_WRAPPER_LEAKS_LOG_REFERENCES = pythonfmu.__version__ == "0.7.0"  # the shipped copy: the same build as its binary
_release = ctypes.pythonapi.Py_DecRef
_release.argtypes, _release.restype = [ctypes.py_object], None


def _drop_repeated_path(entry: str | None) -> None:
    """pythonfmu puts the resources folder first on ``sys.path`` at every fmi2Instantiate: a host that
    instantiates one unpacked FMU many times would get that entry again every time. Keep its first one."""
    if entry and sys.path.count(entry) > 1:
        first = sys.path.index(entry)
        sys.path[first + 1:] = [p for p in sys.path[first + 1:] if p != entry]


def _same(a: Any, b: Any) -> bool:
    try:
        return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))
    except Exception:
        return False


def _is_seq(x: Any) -> bool:
    return isinstance(x, list | tuple)


def _state_type_problem(name: str, old: Any, new: Any, classes: tuple[type, ...] = ()) -> str | None:
    """Why a restored attribute value cannot be what this instance held (None where it can): the same type (None
    on either side allowed: optional state; one of the FMU's state ``classes`` for another: a state of another
    configuration, such as another law), and numbers where the instance holds a sequence of numbers. A state of
    the right names but wrong types (``_x = "abcdef"``) was accepted and failed later, inside a host's call."""
    if old is None or new is None or (type(old) in classes and type(new) in classes):
        return None
    if type(new) is not type(old) and not (isinstance(old, float) and type(new) is int):
        return f"{name} is a {type(new).__name__}, where this FMU holds a {type(old).__name__}"
    numbers = isinstance(old, tuple | list) and old and all(type(v) is float for v in old)
    if numbers and not all(type(v) in (float, int) for v in new):
        return f"{name} holds non-numbers, where this FMU holds numbers"
    return None
