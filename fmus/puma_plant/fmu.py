"""PumaPlant: PUMA 600 joints 1-3 as an FMI 2.0 co-simulation slave, a thin wrapper over :mod:`.dynamics`.

Each doStep holds the (saturated) torque over the step and integrates with ``dynamics.integrate``
(equal RK4 substeps <= ``integrator.max_step``); a joint past its range stops at the limit
(``dynamics.clamp_to_range``). A declared actuator fault (``fault.*``) and the external torque ``tau_ext``
act as ``actuator.advance`` says. The equations and the variable table: the project's ``docs/fmus.md``.
"""

from __future__ import annotations

import math

from nmtf_fmi import (
    Causality,
    DefaultExperiment,
    Fmi2Status,
    TableSlave,
    Variability,
    Variable,
    fmi_index,
    fmi_name,
)

import puma_plant
from puma_plant import actuator, drive, time_grid
from puma_plant.dynamics import (
    MIN_STEP,
    ArmModel,
    clamp_to_range,
    forward_dynamics,
    integrate,
    kinetic_energy,
    potential_energy,
)
from puma_plant.params import IDEAL, VELOCITY_OUTPUTS, Drive, load_puma600

MAX_SUBSTEPS = 100_000  # RK4 substeps one doStep may take (about 1 s of work here): bounded work per call
PARAMS = load_puma600()
_Q_MIN, _Q_MAX = PARAMS.q_min, PARAMS.q_max
_isfinite = math.isfinite

_IN, _OUT, _PAR = Causality.input, Causality.output, Causality.parameter
_CONT, _FIXED = Variability.continuous, Variability.fixed
_ARM = ("q0", "qd0", "payload.mass", "payload.offset")  # what the arm's motion at t0 depends on


def _positive(_slave: object, _j: int, value: float) -> str | None:
    return None if value > 0.0 else "must be > 0"


def _fault_joint(_slave: object, _j: int, value: int) -> str | None:
    return None if value in (0, 1, 2, 3) else "must be 0 (no fault) or a joint 1..3"


def _velocity_code(_slave: object, _j: int, value: int) -> str | None:
    return None if value in (0, 1) else "must be 0 (exact) or 1 (difference)"


def _drive_item(name: str, unit: str, what: str) -> Variable:
    return Variable(name, _PAR, _FIXED, f"{what} of joint {{j}}, >= 0; 0 (the default): none, the paper's ideal "
                    "arm", unit=unit, size=3, attr="_" + name.replace(".", "_"), start=[0.0, 0.0, 0.0], min=0.0)


VARIABLES = (
    Variable("q", _OUT, _CONT, "joint {j} angle as the encoder reads it (a whole multiple of "
             "encoder.resolution[{j}]; exact where it is 0)", unit="rad", display_unit="deg", size=3, attr="_y",
             min=_Q_MIN, max=_Q_MAX, initial_depends_on=("q0[j]", "encoder.resolution[j]")),
    Variable("qd", _OUT, _CONT, "joint {j} angular velocity: exact (velocity_output = 0), or the backward "
             "difference of the output q over the last communication step (1; 0 before the first step)",
             unit="rad/s", display_unit="deg/s", size=3,
             attr="_y", offset=3, initial_depends_on=("qd0[j]", "velocity_output")),
    Variable("u", _IN, _CONT, "joint {j} actuator torque command (saturated to +-u_max[{j}])", unit="N.m",
             size=3, attr="_u", start=0.0),
    Variable("qdd", _OUT, _CONT, "joint {j} angular acceleration under the torques held over the last step, "
             "u_applied + tau_ext", unit="rad/s2",
             display_unit="deg/s2", size=3, get=lambda s, j: s.acceleration()[j],
             initial_depends_on=(*_ARM, "u", "u_max", "tau_ext", "friction.viscous", "friction.coulomb", "armature")),
    Variable("tau_ext", _IN, _CONT, "external torque added at joint {j} (a collision, a cable, a hand; not "
             "limited by the actuator), held over each communication step", unit="N.m", size=3, attr="_tau_ext",
             start=0.0),
    Variable("u_applied", _OUT, _CONT, "joint {j} actuator torque over the last step: u[{j}] saturated to "
             "+-u_max[{j}], times fault.scale while a fault of joint {j} lasts (the last part of a step the fault "
             "starts or ends in); tau_ext not included", unit="N.m", size=3, get=lambda s, j: s.applied_torque()[j],
             initial_depends_on=("u[j]", "u_max[j]")),
    Variable("energy.kinetic", _OUT, _CONT, "kinetic energy 1/2 qd' D(q) qd", unit="J",
             get=lambda s, _: kinetic_energy(s.arm(), s._x[:3], s._x[3:]), initial_depends_on=_ARM),
    Variable("energy.potential", _OUT, _CONT, "gravitational potential energy: sum of m g z, z measured "
             "from the shoulder height", unit="J", get=lambda s, _: potential_energy(s.arm(), s._x[:3]),
             initial_depends_on=("q0", "payload.mass", "payload.offset")),
    Variable("q0", _PAR, _FIXED, "initial angle of joint {j}, within its range", unit="rad", display_unit="deg",
             size=3, attr="_q0", min=_Q_MIN, max=_Q_MAX, on_set=lambda s: s.sync_start()),
    Variable("qd0", _PAR, _FIXED, "initial angular velocity of joint {j}, within +-100 rad/s", unit="rad/s",
             display_unit="deg/s", size=3, attr="_qd0", min=-100.0, max=100.0, on_set=lambda s: s.sync_start()),
    Variable("payload.mass", _PAR, _FIXED, "point mass carried on the forearm axis z3", unit="kg",
             attr="_payload_mass", min=0.0, max=PARAMS.payload_mass_max, on_set=lambda s: s.payload_changed()),
    Variable("payload.offset", _PAR, _FIXED, "payload position along z3 from the frame-3 origin", unit="m",
             attr="_payload_offset", min=PARAMS.payload_offset_range[0], max=PARAMS.payload_offset_range[1],
             on_set=lambda s: s.payload_changed()),
    Variable("u_max", _PAR, _FIXED, "actuator limit of joint {j}: |u_applied[{j}]| <= u_max[{j}]; >= 1e-6",
             unit="N.m", size=3, attr="_u_max", min=1e-6, check=_positive),
    Variable("fault.joint", _PAR, _FIXED, "actuator fault: the joint whose actuator delivers only fault.scale of "
             "its command over [fault.start, fault.start + fault.duration); 0: no fault (the default). A declared "
             "fault is logged at initialization and when it starts and ends", type="Integer", attr="_fault_joint",
             min=0, max=3, check=_fault_joint),
    Variable("fault.start", _PAR, _FIXED, "actuator fault: when it starts (simulation time)", unit="s",
             attr="_fault_start", min=0.0),
    Variable("fault.duration", _PAR, _FIXED, "actuator fault: how long it lasts", unit="s",
             attr="_fault_duration", min=0.0),
    Variable("fault.scale", _PAR, _FIXED, "actuator fault: the share of the commanded (saturated) torque the "
             "faulty joint delivers meanwhile, in [0, 1]; 0: a dropout", unit="1", attr="_fault_scale", min=0.0,
             max=1.0),
    _drive_item("friction.viscous", "N.m.s/rad", "viscous friction"),
    _drive_item("friction.coulomb", "N.m", "Coulomb friction (also the breakaway level: a joint at rest under less "
                "torque sticks exactly)"),
    _drive_item("armature", "kg.m2", "motor inertia reflected through the gears, added to D's diagonal,"),
    _drive_item("actuator.time_constant", "s", "first-order lag from the commanded to the applied torque"),
    _drive_item("encoder.resolution", "rad", "encoder count: the output q is quantised to it"),
    Variable("velocity_output", _PAR, _FIXED, "0 (exact): qd is the arm's velocity; 1 (difference): the backward "
             "difference of the quantised q over the communication step, as a drive without tachometer computes it",
             type="Integer", attr="_velocity_output", start=0, min=0, max=1, check=_velocity_code),
    Variable("integrator.max_step", _PAR, _FIXED, "longest internal RK4 substep; a communication step is "
             f"split into equal substeps no longer than this, at most {MAX_SUBSTEPS} per doStep; >= {MIN_STEP} s",
             unit="s", attr="_max_step", min=MIN_STEP, check=_positive),
)


class PumaPlant(TableSlave):
    """PUMA 600 arm, joints 1-3: torque in, joint angles and velocities out (no direct feedthrough)."""

    author = "puma-nmtf"
    description = "PUMA 600 joints 1-3 (Kim & Shin 1985, Tables II-III): saturated torque in, q and qd out"
    version = puma_plant.__version__
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    variables = VARIABLES
    shipped_modules = ("puma_plant", "nmtf_fmi")
    state_attributes = ("_q0", "_qd0", "_payload_mass", "_payload_offset", "_u_max", "_max_step",
                        "_u", "_x", "_u_held", "_pinned", "_tau_ext", "_fault_joint", "_fault_start",
                        "_fault_duration", "_fault_scale", "_fault_was", "_tau_held", "_friction_viscous",
                        "_friction_coulomb", "_armature", "_actuator_time_constant", "_encoder_resolution",
                        "_velocity_output", "_y")
    derived_attributes = ("_model", "_qdd_cache", "_fault", "_drive")

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._q0 = list(PARAMS.start)
        self._qd0 = [0.0, 0.0, 0.0]
        self._payload_mass = PARAMS.payload.mass
        self._payload_offset = PARAMS.payload.offset
        self._u_max = list(PARAMS.u_max)
        self._max_step = 1e-3
        self._u = [0.0, 0.0, 0.0]
        self._x = (*self._q0, *self._qd0)  # (q1, q2, q3, qd1, qd2, qd3)
        self._u_held = (0.0, 0.0, 0.0)  # torque applied over the last step
        self._pinned: tuple[int, ...] = ()  # joints (0-based) stopped at a limit in the last step
        self._tau_ext = [0.0, 0.0, 0.0]
        self._tau_held = (0.0, 0.0, 0.0)  # tau_ext held over the last step
        self._fault_joint, self._fault_start, self._fault_duration, self._fault_scale = 0, 0.0, 0.0, 0.0
        self._fault = actuator.NO_FAULT  # the declared fault, built at initialization
        self._fault_was = False  # the fault acted over the last step (for its start and end messages)
        self._friction_viscous, self._friction_coulomb, self._armature = [0.0] * 3, [0.0] * 3, [0.0] * 3
        self._actuator_time_constant, self._encoder_resolution = [0.0] * 3, [0.0] * 3
        self._velocity_output = 0
        self._drive = IDEAL  # the declared drive, built at initialization
        self._y = self._x  # the outputs q, qd: the state, or what the encoders and the drive report
        self._model: ArmModel | None = None
        self._qdd_cache: tuple | None = None
        self.register_table()

    # ---- FMI callbacks -------------------------------------------------------------------------------------

    def initialize(self) -> None:
        """Start at (q0, qd0) with the arm model for the chosen payload."""
        self._x = (*self._q0, *self._qd0)
        self._model = self.arm()
        self._drive = self.drive()
        self._y = self._x if self._drive is IDEAL else self._measured(self._x, None, 0.0)
        self._u_held = self._saturated(log=False)
        self._tau_held = tuple(self._tau_ext)
        self._fault, self._fault_was = self.fault(), False
        if self._fault is not actuator.NO_FAULT:
            self.log(f"actuator fault declared: {self._fault.describe()} (fault.joint = {self._fault.joint})",
                     Fmi2Status.warning)

    def step(self, current_time: float, step_size: float) -> bool:
        """Hold the saturated torque over the step, integrate, stop joints at their limits.

        Parameters
        ----------
        current_time : float
            The communication point the step starts at, s.
        step_size : float
            The communication step, s (> 0 and finite: ``do_step`` checked it).

        Returns
        -------
        bool
            Whether the step was accepted. False: refused with a logged reason and the state unchanged (a non-finite u,
            tau_ext or resulting state; more than ``MAX_SUBSTEPS`` RK4 substeps, logged as a discard).
        """
        u1, u2, u3 = self._u
        if not (_isfinite(u1) and _isfinite(u2) and _isfinite(u3)):
            return self._refuse_torque(current_time)
        e1, e2, e3 = self._tau_ext
        if not (_isfinite(e1) and _isfinite(e2) and _isfinite(e3)):
            return self._refuse_torque(current_time, "tau_ext")
        m1, m2, m3 = self._u_max
        within = -m1 <= u1 <= m1 and -m2 <= u2 <= m2 and -m3 <= u3 <= m3
        u = (u1, u2, u3) if within else self._saturated(log=True)
        if step_size > MAX_SUBSTEPS * self._max_step * (1.0 + 1e-9):  # a product, not integrate's division: hot path
            substeps = time_grid.substeps(step_size, self._max_step)
            return self.refuse(f"doStep at t = {current_time!r} s over {step_size!r} s would take {substeps} RK4 "
                               f"substeps of integrator.max_step = {self._max_step!r} s, more than {MAX_SUBSTEPS} in "
                               "one call: use shorter communication steps; step refused, state unchanged",
                               Fmi2Status.discard)
        fault, arm_drive = self._fault, self._drive
        ideal = fault is actuator.NO_FAULT and arm_drive is IDEAL
        if ideal and e1 == 0.0 and e2 == 0.0 and e3 == 0.0:  # the ideal arm: the hot path
            x, applied = integrate(self._model, self._x, u, step_size, self._max_step), u
        else:
            x, applied = actuator.advance(self._model, self._x, u, current_time, step_size, self._max_step, fault,
                                          (e1, e2, e3), arm_drive, self._u_held)
        if not _isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5]):
            return self.refuse(f"integrating from t = {current_time!r} s over {step_size!r} s gave a non-finite "
                               "state; step refused, state unchanged (try a smaller integrator.max_step)")
        x, hit = clamp_to_range(x, _Q_MIN, _Q_MAX)
        if hit or self._pinned:
            self._note_limits(hit, x, current_time + step_size)
        if fault is not actuator.NO_FAULT:
            self._note_fault(fault, current_time, step_size)
        self._y = x if arm_drive is IDEAL else self._measured(x, self._y, step_size)
        self._x = x
        self._u_held = applied
        self._tau_held = (e1, e2, e3)
        return True

    def state_restored(self) -> None:
        """Rebuild the arm model and the fault and drop the acceleration cache."""
        self._model = None
        self._model = self.arm()
        self._qdd_cache = None
        self._fault = self.fault() if self._initialized else actuator.NO_FAULT
        self._drive = self.drive() if self._initialized else IDEAL

    # ---- values for the outputs and setters ------------------------------------------------------------------

    def arm(self) -> ArmModel:
        """The lumped arm model for the current payload (built once, rebuilt after a payload change).

        Returns
        -------
        ArmModel
            For ``payload.mass`` and ``payload.offset``.
        """
        if self._model is None:
            self._model = ArmModel.from_params(PARAMS.with_payload(self._payload_mass, self._payload_offset))
        return self._model

    def drive(self) -> Drive:
        """The drive the parameters declare (``IDEAL`` itself for the ideal one).

        Returns
        -------
        Drive
            From ``friction.*``, ``armature``, ``actuator.time_constant``, ``encoder.resolution`` and
            ``velocity_output``.
        """
        d = Drive(tuple(self._friction_viscous), tuple(self._friction_coulomb), tuple(self._armature),
                        tuple(self._actuator_time_constant), tuple(self._encoder_resolution),
                        VELOCITY_OUTPUTS[int(self._velocity_output)])
        return IDEAL if d.ideal else d

    def _measured(self, x: tuple[float, ...], before: tuple[float, ...] | None, h: float) -> tuple[float, ...]:
        """The outputs q, qd as the drive reports them (``drive.measured``)."""
        return drive.measured(self._drive, x, before, h, _Q_MIN, _Q_MAX)

    def fault(self) -> actuator.ActuatorFault:
        """The declared actuator fault (``actuator.NO_FAULT`` itself where the parameters declare none).

        Returns
        -------
        actuator.ActuatorFault
            From ``fault.joint``, ``fault.start``, ``fault.duration`` and ``fault.scale``.
        """
        f = actuator.ActuatorFault(int(self._fault_joint), self._fault_start, self._fault_duration,
                                   self._fault_scale)
        return f if f.declared else actuator.NO_FAULT

    def applied_torque(self) -> tuple[float, float, float]:
        """Torque held over the last step; before initialization, the saturated current input.

        Returns
        -------
        tuple of 3 float
            The output ``u_applied``, N m.
        """
        return self._u_held if self._initialized else self._saturated(log=False)

    def acceleration(self) -> tuple[float, float, float]:
        """qdd at the current state under :meth:`applied_torque` (cached per step).

        Returns
        -------
        tuple of 3 float
            The output ``qdd`` (under ``u_applied`` + ``tau_ext``), rad/s^2.
        """
        x, u, c = self._x, self.applied_torque(), self._qdd_cache
        e = self._tau_held if self._initialized else tuple(self._tau_ext)
        if c is None or c[0] is not x or c[1] is not u or c[2] != e:
            total = (u[0] + e[0], u[1] + e[1], u[2] + e[2])
            d = self._drive if self._initialized else self.drive()
            qdd = (forward_dynamics(self.arm(), x[:3], x[3:], total) if d.rigid
                   else drive.acceleration(self.arm(), d, x, total))
            c = self._qdd_cache = (x, u, e, qdd)
        return c[3]

    def sync_start(self) -> None:
        """Before initialization the outputs show the start state (q0, qd0)."""
        if not self._initialized:
            self._x = self._y = (*self._q0, *self._qd0)

    def payload_changed(self) -> None:
        """Forget the arm model: the next use rebuilds it with the new payload."""
        self._model = None

    # ---- helpers ---------------------------------------------------------------------------------------------

    def _saturated(self, log: bool) -> tuple[float, float, float]:
        out = []
        for j, (v, lim) in enumerate(zip(self._u, self._u_max, strict=True)):
            if v > lim or v < -lim:
                if log:
                    self.log_once(f"saturated:{j}", f"{fmi_name('u', j)} = {v!r} N.m exceeds "
                                  f"{fmi_name('u_max', j)} = {lim!r} N.m: saturated (logged once per joint)")
                v = lim if v > 0.0 else -lim
            out.append(v)
        return out[0], out[1], out[2]

    def _refuse_torque(self, t: float, base: str = "u") -> bool:
        values = self._u if base == "u" else self._tau_ext
        bad = ", ".join(f"{fmi_name(base, j)} = {v!r}" for j, v in enumerate(values) if not _isfinite(v))
        return self.refuse(f"torque input {bad} N.m is not finite: step from t = {t!r} s refused, state unchanged")

    def _note_fault(self, fault: actuator.ActuatorFault, t: float, h: float) -> None:
        """Log the fault's start and end as the steps cross them."""
        acting = any(fault.active(a + 0.5 * n) for a, n in actuator.pieces(fault, t, h))
        if acting and not self._fault_was:
            self.log(f"actuator fault active from t = {max(t, fault.start)!r} s: {fault.describe()}",
                     Fmi2Status.warning)
        elif self._fault_was and not acting:
            self.log(f"actuator fault of joint {fault.joint} ended at t = {fault.end!r} s", Fmi2Status.warning)
        self._fault_was = acting

    def _note_limits(self, hit: tuple[int, ...], x: tuple[float, ...], t: float) -> None:
        for j in hit:
            if j not in self._pinned:
                side = "upper" if x[j] == _Q_MAX[j] else "lower"
                self.log(f"joint {fmi_index(j)} reached its {side} limit by t = {t!r} s: {fmi_name('q', j)} stopped at "
                         f"{math.degrees(x[j]):g} deg, {fmi_name('qd', j)} = 0 (range "
                         f"{math.degrees(_Q_MIN[j]):g} .. {math.degrees(_Q_MAX[j]):g} deg)", Fmi2Status.warning)
        self._pinned = hit
