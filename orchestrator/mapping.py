"""The one mapping from a scenario to what runs it: FMU parameters, the in-process controller and the arms.

Every path that runs a scenario goes through here: the co-simulation (``runner``), the SSP export, the
benchmark's in-process loops, the PI design and the first-sample figures. A test sets every scenario key and
proves that the controller FMU builds exactly :func:`controller_config` from :func:`controller_parameters`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from nmtf_controller import nmtf, plus
from nmtf_controller.choices import COUPLINGS, LAWS, NMTF_PLUS, VARIANTS
from nmtf_controller.pi import PIGains
from puma_plant.params import VELOCITY_OUTPUTS, Drive, Puma600, load_drive_preset, load_puma600

from .scenario import Scenario

VELOCITY_CODE = {name: code for code, name in enumerate(VELOCITY_OUTPUTS)}  # the plant FMU's `velocity_output`
GAIN_NAMES = ("kp", "ki_p", "ki_v", "kd")
Vec3 = tuple[float, float, float]
Box = tuple[Vec3, Vec3]  # (b_p, b_v), rad and rad/s


def indexed(base: str, values) -> dict[str, float]:
    """``{"base[1]": v1, "base[2]": v2, "base[3]": v3}``: FMI structured names of a 3-vector."""
    return {f"{base}[{j + 1}]": float(v) for j, v in enumerate(values)}


def plant_arm(s: Scenario) -> Puma600:
    """The arm as it is (the plant FMU's payload)."""
    return load_puma600().with_payload(s.plant.payload_mass, s.plant.payload_offset)


def plant_drive(s: Scenario) -> Drive:
    """The plant's drives: the preset's, with every item the scenario sets in its place."""
    p = s.plant
    base = load_drive_preset(p.preset)
    given = {"viscous": p.viscous, "coulomb": p.coulomb, "armature": p.armature,
             "time_constant": p.actuator_time_constant, "resolution": p.encoder_resolution,
             "velocity_output": p.velocity_output}
    return replace(base, **{k: v for k, v in given.items() if v is not None})


def model_drive(s: Scenario) -> Drive:
    """The friction, armature and actuator lag NMTF+'s model knows: its model preset's, with every item the scenario
    sets in its place (the preset's encoders are the plant's business: the model has none)."""
    c = s.controller
    given = {"viscous": c.model_viscous, "coulomb": c.model_coulomb, "armature": c.model_armature,
             "time_constant": c.model_time_constant}
    known = replace(load_drive_preset(c.model_preset), **{k: v for k, v in given.items() if v is not None})
    return Drive(viscous=known.viscous, coulomb=known.coulomb, armature=known.armature,
                 time_constant=known.time_constant)


def rest_counts(s: Scenario) -> Vec3 | None:
    """The encoder counts (rad) by which rest is judged where the plant reports the differenced velocity of
    quantised angles (``metrics.at_rest``); None where its velocities are exact."""
    drive = plant_drive(s)
    return drive.resolution if drive.velocity_output == "difference" else None


def told_encoder(s: Scenario) -> Vec3 | None:
    """The encoder counts (rad) the paper's law is told (``controller.model_encoder_resolution``); None where it is
    told none (every count 0) or runs NMTF+, which does not use them."""
    c = s.controller
    if c.law == NMTF_PLUS or c.model_encoder_resolution is None or not any(v > 0.0 for v in c.model_encoder_resolution):
        return None
    return tuple(float(v) for v in c.model_encoder_resolution)  # type: ignore[return-value]


def believed_arm(s: Scenario) -> Puma600:
    """The arm as the controller believes it (``controller.model_payload_*``)."""
    return load_puma600().with_payload(s.controller.model_payload_mass, s.controller.model_payload_offset)


def input_delay(s: Scenario) -> int:
    """Samples from the controller's output to the plant holding it: 1 under the jacobi coupling."""
    return COUPLINGS.index(s.run.coupling)


def design_inputs(s: Scenario, sample_period: float | None = None) -> tuple:
    """The arguments of the PI gain rule (``design_pi``) for a scenario: equal inputs, the same design."""
    c = s.controller
    box = tuple(None if b is None else tuple(b) for b in (c.b_p, c.b_v))
    return (believed_arm(s), tuple(s.move.q_target), sample_period or c.sample_period, s.run.coupling, *box,
            told_encoder(s))


def plant_parameters(s: Scenario) -> dict[str, float]:
    """The plant FMU's parameters for a scenario (``fault.*`` only where a fault is declared)."""
    out: dict[str, float] = {
        **indexed("q0", s.move.q0),
        **indexed("qd0", s.move.qd0),
        "payload.mass": s.plant.payload_mass,
        "payload.offset": s.plant.payload_offset,
        "integrator.max_step": s.plant.max_step,
    }
    if s.fault.joint:
        out.update({"fault.joint": s.fault.joint, "fault.start": s.fault.start, "fault.duration": s.fault.duration,
                    "fault.scale": s.fault.scale})
    d = plant_drive(s)
    if not d.ideal:
        out.update({**indexed("friction.viscous", d.viscous), **indexed("friction.coulomb", d.coulomb),
                    **indexed("armature", d.armature), **indexed("actuator.time_constant", d.time_constant),
                    **indexed("encoder.resolution", d.resolution),
                    "velocity_output": VELOCITY_CODE[d.velocity_output]})
    return out


_DEG = math.pi / 180.0
# each FMU parameter a scenario sets: its scenario key, and the FMU's unit per the scenario's (rad per deg)
SCENARIO_KEYS: dict[str, tuple[str, float, str]] = {
    "q0": ("move.q0_deg", _DEG, "deg"), "qd0": ("move.qd0_deg_s", _DEG, "deg/s"),
    "q_target": ("move.q_target_deg", _DEG, "deg"),
    "payload.mass": ("plant.payload_mass", 1.0, "kg"), "payload.offset": ("plant.payload_offset", 1.0, "m"),
    "integrator.max_step": ("plant.max_step", 1.0, "s"),
    "fault.joint": ("fault.joint", 1.0, ""), "fault.start": ("fault.start", 1.0, "s"),
    "fault.duration": ("fault.duration", 1.0, "s"), "fault.scale": ("fault.scale", 1.0, ""),
    "friction.viscous": ("plant.viscous", 1.0, "N m s/rad"), "friction.coulomb": ("plant.coulomb", 1.0, "N m"),
    "armature": ("plant.armature", 1.0, "kg m^2"),
    "actuator.time_constant": ("plant.actuator_time_constant", 1.0, "s"),
    "encoder.resolution": ("plant.encoder_resolution_deg", _DEG, "deg"),
    "lambda": ("controller.lam", 1.0, "N m"), "eta": ("controller.eta", 1.0, ""),
    "sample_period": ("controller.sample_period", 1.0, "s"), "sync_every": ("controller.sync_every", 1.0, ""),
    "model.payload_mass": ("controller.model_payload_mass", 1.0, "kg"),
    "model.payload_offset": ("controller.model_payload_offset", 1.0, "m"),
    "replan_period": ("controller.replan_period", 1.0, "s"), "plan_starts": ("controller.plan_starts", 1.0, ""),
    "plan_max_iter": ("controller.plan_max_iter", 1.0, ""),
    "b_p": ("controller.b_p_deg", _DEG, "deg"), "b_v": ("controller.b_v_deg_s", _DEG, "deg/s"),
    "model.encoder.resolution": ("controller.model_encoder_resolution_deg", _DEG, "deg"),
}


def parameter_problems(s: Scenario) -> list[str]:
    """Every parameter of ``s`` that one of the FMUs would refuse by what it declares (type, 32-bit Integers,
    finite, min/max: ``nmtf_fmi.variables.declared_problem`` on the FMUs' own variable tables), in the scenario's
    terms. Checked before a run touches anything (issue 32: the scenario's checks and the FMUs' cannot drift)."""
    from nmtf_controller.fmu import VARIABLES as CONTROLLER  # here: the FMU classes import pythonfmu, which a
    from nmtf_fmi.variables import declared_problem, expand, parse_fmi_name  # scenario's mapping (the in-process
    from puma_plant.fmu import VARIABLES as PLANT  # loop, the optimum) does not otherwise need

    problems = []
    for fmu, table, params in (("plant", PLANT, plant_parameters(s)), ("controller", CONTROLLER,
                                                                       controller_parameters(s))):
        scalars = {x.name: x for x in expand(table)}
        for name, value in params.items():
            why = declared_problem(scalars[name], value) if name in scalars else f"is not a parameter of the {fmu} FMU"
            if why is None:
                continue
            base, index = parse_fmi_name(name)
            key, per, unit = SCENARIO_KEYS.get(base, (None, 1.0, ""))
            where = f"the {fmu} FMU's {name} = {value!r} {why}"
            if key is None:
                problems.append(where)
            else:
                shown = f"{value / per:.6g}" if isinstance(value, float) and per != 1.0 else repr(value)
                element = f" (joint {index + 1})" if index is not None else ""
                problems.append(f"{key} = {shown}{' ' + unit if unit else ''}{element} is refused: {where}")
    return problems


def world(s: Scenario) -> dict[str, Any]:
    """What departs from the plan in ``s``, as ``run_inprocess`` takes it: the fault, the external torque and the
    controller's inputs at initialisation."""
    return {"fault": s.fault, "pulse": s.disturbance, "start_inputs": start_inputs(s), "arm_drive": plant_drive(s)}


def start_inputs(s: Scenario) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """What the controller measures at initialisation under ``run.initial_inputs``: None where the host propagates
    the plant's initial outputs; else the controller FMU's start values of q and qd."""
    if s.run.initial_inputs == "propagate":
        return None
    return tuple(load_puma600().start), (0.0, 0.0, 0.0)


def controller_parameters(s: Scenario, gains: PIGains | None = None,
                          box: Box | None = None) -> dict[str, float | int | bool]:
    """The controller FMU's parameters for a scenario.

    Parameters
    ----------
    s : Scenario
    gains : PIGains, optional
        Set as ``kp[j]`` .. ``kd[j]``; None leaves them unset, and the FMU runs the gain rule itself.
    box : (b_p, b_v), optional
        Replaces the scenario's hand-off box (a design's fitted box).
    """
    c = s.controller
    out: dict[str, float | int | bool] = {
        **indexed("q_target", s.move.q_target),
        "lambda": c.lam,
        "eta": c.eta,
        "sample_period": c.sample_period,
        "sync": c.sync,
        "sync_every": c.sync_every,
        "variant": VARIANTS.index(c.variant),
        "end_game": c.end_game,
        "model.payload_mass": c.model_payload_mass,
        "model.payload_offset": c.model_payload_offset,
        "input_delay": input_delay(s),
    }
    if c.model_encoder_resolution is not None and any(v > 0.0 for v in c.model_encoder_resolution):
        out.update(indexed("model.encoder.resolution", c.model_encoder_resolution))
    if c.law == NMTF_PLUS:
        out.update({"law": LAWS.index(c.law), "replan_period": c.replan_period, "plan_starts": c.plan_starts,
                    "plan_max_iter": c.plan_max_iter, "estimate_payload": c.estimate_payload})
        d = model_drive(s)
        if not d.rigid:
            out.update({**indexed("model.friction.viscous", d.viscous), **indexed("model.friction.coulomb", d.coulomb),
                        **indexed("model.armature", d.armature)})
        if any(d.time_constant):
            out.update(indexed("model.actuator.time_constant", d.time_constant))
    b_p, b_v = box if box is not None else (c.b_p, c.b_v)
    if b_p is not None:
        out.update(indexed("b_p", b_p))
    if b_v is not None:
        out.update(indexed("b_v", b_v))
    if gains is not None:
        for name in GAIN_NAMES:
            out.update(indexed(name, getattr(gains, name)))
    return out


def controller_config(s: Scenario, gains: PIGains | None = None, box: Box | None = None) -> nmtf.ControllerConfig:
    """The law's configuration the controller FMU builds from :func:`controller_parameters` ``(s, gains, box)``.

    Raises
    ------
    ValueError
        No ``gains`` and the gain rule finds no design (its verdict).
    """
    c = s.controller
    b_p, b_v = box if box is not None else (c.b_p, c.b_v)
    extra: dict[str, Any] = {"gains": gains} if gains is not None else {}
    if b_p is not None:
        extra["b_p"] = tuple(b_p)
    if b_v is not None:
        extra["b_v"] = tuple(b_v)
    told = told_encoder(s)
    if told is not None:
        extra["encoder"] = told
    return nmtf.default_config(believed_arm(s), s.move.q_target, c.sample_period, s.run.coupling, lam=c.lam,
                               eta=c.eta, sync=c.sync, sync_every=c.sync_every, variant=c.variant,
                               end_game=c.end_game, **extra)


def plus_config(s: Scenario) -> plus.PlusConfig | None:
    """NMTF+'s settings as the controller FMU builds them from its parameters; None for the paper's law."""
    c = s.controller
    if c.law != NMTF_PLUS:
        return None
    return plus.PlusConfig(replan_period=c.replan_period, max_iter=c.plan_max_iter, starts=c.plan_starts,
                           estimate_payload=c.estimate_payload, input_delay=input_delay(s), model_drive=model_drive(s))
