"""NMTF+ (law = 1) through the built NmtfController.fmu: equal to the in-process law, replayable, honest outputs.

CasADi is in the test extra (CI runs everything here); on a machine without it these tests skip, and
``test_law_1_without_casadi_refuses_naming_the_package`` runs instead.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import zipfile
from typing import Any

import pytest
from fmpy.fmi2 import fmi2Error as ERROR
from fmpy.fmi2 import fmi2OK as OK
from nmtf_controller import plus
from puma_plant.params import load_puma600
from test_controller_fmu import IN, MODE, Q0_II, QF_II, X0_II, Make, U, closed_loop, config, started

from orchestrator.cosim.inprocess import run_inprocess

casadi = pytest.importorskip("casadi", reason="NMTF+ needs the optimal extra (casadi)")

P = load_puma600()
PLUS_OUT = ["plan_T", "plan_J", "payload_estimate"]
PLUS_INT = ["replans", "replans_missed"]


def plus_outputs(ctrl: Any) -> tuple:
    return (*ctrl.get(PLUS_OUT), *ctrl.fmu.getInteger([ctrl.vr[n] for n in PLUS_INT]))


def plus_loop(ctrl: Any, x0, n: int, k0: int = 0) -> tuple[list, list, tuple]:
    """The Gauss-Seidel loop of ``closed_loop``, also recording the NMTF+ outputs each sample."""
    rows, extra, x = [], [], x0
    for k in range(k0, k0 + n):
        step, x = closed_loop(ctrl, x, 1, k0=k)
        rows += step
        extra.append(plus_outputs(ctrl))
    return rows, extra, x


def test_nmtf_plus_through_the_fmu_equals_the_in_process_loop_bit_for_bit(make_controller: Make) -> None:
    ctrl = started(make_controller, {"law": 1})
    before = plus_outputs(ctrl)
    rows, extra, _ = plus_loop(ctrl, X0_II, 300)
    ctx = plus.make_context(config(), plus.PlusConfig(), P)
    rec = run_inprocess(P, P, config(), Q0_II, (0.0, 0.0, 0.0), 0.299, plus_ctx=ctx)
    assert [tuple(r[:3]) for r in rows] == [tuple(u) for u in rec.u.tolist()]
    assert [tuple(r[7:10]) for r in rows] == [tuple(m) for m in rec.mode.tolist()]
    final = rec.final_state
    assert isinstance(final, plus.PlusState)
    assert extra[-1] == (final.plan.t_end, final.plan.J, final.payload, final.replans, final.missed)
    assert final.replans >= 5 and rows[-1][7:10] == (1, 1, 1)  # it re-planned and handed over to PI
    assert math.isfinite(before[0]) and before[3:] == (0, 0)  # the first plan exists before the first sample
    assert any(s == OK and "the plan ended" in m for s, m in ctrl.messages)
    assert all(math.isnan(v) for v in rows[-1][3:7])  # lambda_j, T_sync belong to the paper's law


def test_nmtf_plus_reaches_the_target_and_beats_the_paper_law(make_controller: Make) -> None:
    """Case II: NMTF+ comes to rest at the target and its J to rest is below the paper law's (88.8 N m s)."""
    ctrl = started(make_controller, {"law": 1})
    rows, _, x = plus_loop(ctrl, X0_II, 300)
    assert max(abs(x[j] - QF_II[j]) for j in range(3)) < math.radians(0.05)
    assert max(abs(v) for v in x[3:]) < 0.01
    cost = sum(100.0 + sum(abs(u) for u in r[:3]) for r in rows[:240]) * 1e-3
    assert cost < 70.0  # the coupled optimum is 64.6 N m s (docs/benchmarks.md)
    assert all(abs(u) <= m for r in rows for u, m in zip(r[:3], P.u_max, strict=True))


@pytest.mark.parametrize("checkpoint", [30, 130])
def test_fmu_state_in_the_middle_of_a_move_replays_bit_for_bit(make_controller: Make, checkpoint: int) -> None:
    """The plan, the pending re-plan and the estimator are hidden state: a restored state replays exactly."""
    ctrl = started(make_controller, {"law": 1, "model.payload_mass": 1.0})  # the estimator has work to do
    _, _, x = plus_loop(ctrl, X0_II, checkpoint)
    state = ctrl.fmu.getFMUstate()
    blob = ctrl.fmu.serializeFMUstate(state)
    first = repr(plus_loop(ctrl, x, 120, k0=checkpoint))  # repr: bit for bit, and NaN equals NaN
    ctrl.fmu.setFMUstate(state)
    assert repr(plus_loop(ctrl, x, 120, k0=checkpoint)) == first
    other = started(make_controller, {"lambda": 50.0})  # the paper's law, another configuration
    other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(blob))
    assert repr(plus_loop(other, x, 120, k0=checkpoint)) == first
    ctrl.fmu.freeFMUstate(state)


def test_wrong_believed_payload_is_estimated_and_the_arm_still_comes_to_rest(make_controller: Make) -> None:
    """The plant carries 2.25 kg, the controller believes 0 kg: the estimate finds the load."""
    from puma_plant.dynamics import ArmModel, clamp_to_range, integrate

    loaded = P.with_payload(P.full_load_mass)
    model = ArmModel.from_params(loaded)
    ctrl = started(make_controller, {"law": 1})
    x = X0_II
    for k in range(320):
        ctrl.set(dict(zip(IN, x, strict=True)))
        ctrl.fmu.doStep(k * 1e-3, 1e-3)
        u = ctrl.get(U)
        x = clamp_to_range(integrate(model, x, tuple(u), 1e-3, 1e-3), P.q_min, P.q_max)[0]
    estimate = ctrl.get(["payload_estimate"])[0]
    assert abs(estimate - P.full_load_mass) < 0.05
    assert max(abs(x[j] - QF_II[j]) for j in range(3)) < math.radians(0.05)
    assert ctrl.fmu.getInteger([ctrl.vr[n] for n in MODE]) == [1, 1, 1]


def test_law_0_outputs_of_nmtf_plus_are_neutral(make_controller: Make) -> None:
    ctrl = started(make_controller)
    closed_loop(ctrl, X0_II, 5)
    t, j, m, replans, missed = plus_outputs(ctrl)
    assert math.isnan(t) and math.isnan(j) and math.isnan(m) and (replans, missed) == (0, 0)


def test_replan_period_that_is_not_a_multiple_of_the_sample_period_fails_initialization(make_controller: Make
                                                                                        ) -> None:
    ctrl = make_controller()
    assert ctrl.status_of(lambda: ctrl.initialize({**dict(zip(IN, X0_II, strict=True)),
                                                   "law": 1, "replan_period": 0.0205})) == ERROR
    assert any("whole multiple of sample_period" in m for _, m in ctrl.messages), ctrl.messages
    assert ctrl.status_of(lambda: ctrl.fmu.doStep(0.0, 1e-3)) == ERROR


def test_law_1_without_casadi_refuses_naming_the_package(controller_fmu, tmp_path) -> None:
    """In a host Python without casadi, law 1 fails initialization with a message naming the package."""
    script = f"""
import builtins, sys
real_import = builtins.__import__
def no_casadi(name, *args, **kwargs):
    if name == "casadi" or name.startswith("casadi."):
        raise ImportError("No module named 'casadi'")
    return real_import(name, *args, **kwargs)
builtins.__import__ = no_casadi
from fmpy import simulate_fmu
messages = []
def logger(*args):
    messages.append(args[-1].decode() if isinstance(args[-1], bytes) else str(args[-1]))
try:
    simulate_fmu({str(controller_fmu)!r}, start_values={{"law": 1}}, stop_time=0.01, logger=logger,
                 debug_logging=True)
except Exception as exc:
    print("raised", type(exc).__name__)
print("\\n".join(messages))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert "needs the Python package 'casadi'" in out.stdout + out.stderr, out.stdout + out.stderr



def test_the_fmu_ships_the_compiled_problem_and_a_fresh_host_needs_no_compiler(controller_fmu, tmp_path) -> None:
    """In a fresh process with an empty cache, law 1 uses the library inside the FMU and never calls a compiler."""
    with zipfile.ZipFile(controller_fmu) as zf:
        assert any(n.startswith("resources/nmtf_controller/_compiled/nmtf_plus_") for n in zf.namelist())
    called = tmp_path / "compiler-called"
    cc = tmp_path / "cc"
    cc.write_text(f"#!/bin/sh\ntouch {called}\nexit 1\n")
    cc.chmod(0o755)
    cache = tmp_path / "cache"
    script = f"""
from fmpy import simulate_fmu
r = simulate_fmu({str(controller_fmu)!r}, start_values={{"law": 1}}, stop_time=0.05, output=["replans"])
print("replans", int(r["replans"][-1]))
"""
    env = {**os.environ, "PUMA_NMTF_CACHE": str(cache), "CC": str(cc)}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    # alone, the controller's inputs stay at the start: the arm does not follow the plan, the guard re-plans too
    assert int(out.stdout.split("replans")[1].split()[0]) >= 2, out.stdout + out.stderr
    assert not called.exists() and not (cache.exists() and any(cache.iterdir()))


def test_law_0_set_explicitly_is_the_paper_law_bit_for_bit(make_controller: Make) -> None:
    """Setting law = 0 (and every NMTF+ parameter) changes nothing: the paper's law, as without them."""
    plain = closed_loop(started(make_controller), X0_II, 260)[0]
    nmtf_plus_settings = {"law": 0, "replan_period": 0.05, "plan_max_iter": 3, "plan_starts": 2, "input_delay": 1,
                          "estimate_payload": False}
    assert repr(closed_loop(started(make_controller, nmtf_plus_settings), X0_II, 260)[0]) == repr(plain)


SCENARIO_CASES = {  # controller.* NMTF+ keys of a scenario -> what must reach the FMU and the in-process law alike
    "defaults": {},
    "slow-replans": {"replan_period": 0.04, "plan_max_iter": 20},
    "two-starts-no-estimate": {"plan_starts": 2, "estimate_payload": False, "model_payload_mass": 1.0},
}


@pytest.mark.parametrize("case", list(SCENARIO_CASES))
def test_every_nmtf_plus_scenario_key_reaches_the_fmu_and_the_in_process_law_alike(make_controller: Make,
                                                                                   case: str) -> None:
    from dataclasses import replace

    from orchestrator import mapping, scenario

    s = scenario.load("case-ii-plus")
    s = replace(s, controller=replace(s.controller, **SCENARIO_CASES[case]))
    params = mapping.controller_parameters(s)
    assert params["law"] == 1 and params["input_delay"] == 0
    ctrl = started(make_controller, params)
    rows, _, _ = plus_loop(ctrl, X0_II, 90)
    believed = P.with_payload(s.controller.model_payload_mass)
    cfg = config(payload=s.controller.model_payload_mass)
    ctx = plus.make_context(cfg, mapping.plus_config(s), believed)
    rec = run_inprocess(P, believed, cfg, Q0_II, (0.0, 0.0, 0.0), 0.089, plus_ctx=ctx)
    assert [tuple(r[:3]) for r in rows] == [tuple(u) for u in rec.u.tolist()]
    jacobi = replace(s, run=replace(s.run, coupling="jacobi"))
    assert mapping.controller_parameters(jacobi)["input_delay"] == mapping.plus_config(jacobi).input_delay == 1


SITUATIONS = {  # what the FMU is given -> what its log must hold (and "-..." what it must not)
    "its own library": ["NMTF+ solves the compiled problem nmtf_plus_", "(shipped in the FMU), generated by "
                        f"CasADi {casadi.__version__}, as this host's", "-compiling", "-uncompiled"],
    "another casadi's library": ["(shipped in the FMU), generated by CasADi 3.7.0, loaded by this host's CasADi "
                                 f"{casadi.__version__} (the library calls nothing of CasADi's", "-compiling",
                                 "-uncompiled"],
    "no library, the machine's cache": ["NMTF+ solves the compiled problem nmtf_plus_", "(from this machine's cache",
                                        "-compiling", "-uncompiled"],
    "no library, a failing compiler": ["compiling its problem for this machine now, inside exitInitializationMode",
                                       "and compiling it failed", "runs the uncompiled problem", "-solves the"],
    "no library, no compiler": ["and it cannot be compiled here: no C compiler (cc or gcc on PATH, or $CC)",
                                "runs the uncompiled problem", "-compiling its problem", "-solves the"],
}


@pytest.mark.parametrize("situation", list(SITUATIONS))
def test_the_fmu_logs_which_compiled_problem_it_solves_or_why_none(controller_fmu, tmp_path, situation: str) -> None:
    """Issue 31 item 4. The shipped library serves any CasADi (its manifest naming another one stands for a library
    generated by it: benchmarks/casadi_abi.py loads real ones across 3.6.6-3.8.2, bit for bit); without one the
    FMU takes the machine's cache, or says it compiles (and, failing, why), or that there is no compiler, and runs
    the uncompiled problem. Each situation is one line about the library, at the status it is."""
    import shutil

    from nmtf_controller import library
    from nmtf_controller.manifest import manifest_of

    unpacked = tmp_path / "fmu"
    with zipfile.ZipFile(controller_fmu) as zf:
        zf.extractall(unpacked)
    shipped = unpacked / "resources" / "nmtf_controller" / "_compiled"
    cache = tmp_path / "cache"
    env = {**os.environ, "PUMA_NMTF_CACHE": str(cache)}
    if situation == "another casadi's library":
        for manifest in shipped.glob("*.sha256"):
            manifest.write_text(f"{manifest.read_text().splitlines()[0]}\ncasadi 3.7.0\n")
    if situation.startswith("no library"):
        for lib in shipped.glob("*.so"):
            lib.unlink()
    if situation == "no library, the machine's cache":
        good = library.find_library()
        cache.mkdir()
        shutil.copy2(good, cache / good.name)
        shutil.copy2(manifest_of(good), cache / manifest_of(good).name)
    elif situation == "no library, a failing compiler":
        env["CC"] = "/bin/false"
    elif situation == "no library, no compiler":
        bare = tmp_path / "bin"  # a PATH with a python3 and no cc or gcc
        bare.mkdir()
        (bare / "python3").symlink_to(sys.executable)
        env["PATH"] = str(bare)
        env.pop("CC", None)
    script = f"""
from fmpy import simulate_fmu
messages = []
def logger(*args):
    messages.append(f"{{args[2]}} " + (args[-1].decode() if isinstance(args[-1], bytes) else str(args[-1])))
r = simulate_fmu({str(unpacked)!r}, start_values={{"law": 1}}, stop_time=0.03, output=["replans", "replans_missed"],
                 logger=logger, debug_logging=True)
print("re-plans tried", int(r["replans"][-1] + r["replans_missed"][-1]))
print("\\n".join(messages))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr
    for expected in SITUATIONS[situation]:
        assert (expected[1:] not in out.stdout) if expected.startswith("-") else (expected in out.stdout), out.stdout
    about = [line for line in out.stdout.splitlines() if "NMTF+" in line and ("compiled problem" in line
                                                                             or "compiling" in line)]
    ok, warning = "0 NMTF+ solves", "1 NMTF+: "
    assert [line[:len(ok if line.startswith("0") else warning)] for line in about] == (
        [warning, warning] if "failing" in situation else [warning] if "no compiler" in situation else [ok]), about
    assert int(out.stdout.split("re-plans tried")[1].split()[0]) >= 2  # at 0 and 20 ms, and the guard's


def test_nmtf_plus_with_a_moving_target_fails_initialization_naming_the_variable(make_controller: Make) -> None:
    ctrl = make_controller()
    assert ctrl.status_of(lambda: ctrl.initialize({**dict(zip(IN, X0_II, strict=True)),
                                                   "law": 1, "qd_target[2]": 0.1})) == ERROR
    assert any("plans to rest" in m and "qd_target[2] = 0.1" in m for _, m in ctrl.messages), ctrl.messages
    assert ctrl.status_of(lambda: ctrl.fmu.doStep(0.0, 1e-3)) == ERROR


def test_nmtf_plus_keeps_the_host_s_time(make_controller: Make) -> None:
    """Issue 32 W4: NMTF+ counted samples and ignored the host's time. Started at t = 0.5 s it gives the torques
    of a start at 0 (the move does not depend on the clock) and plan_T in the host's time; a host that skips the
    first 100 samples finds the law 100 samples on, and the arm, still at its start, leaves the plan: re-planned."""
    from test_controller_fmu import H, plant_step

    def run(start: float, skip: int = 0) -> tuple[list, float, int, int]:
        ctrl = make_controller()
        ctrl.fmu.setupExperiment(startTime=start)
        ctrl.fmu.enterInitializationMode()
        ctrl.set_any({**dict(zip(IN, X0_II, strict=True)), "law": 1})
        ctrl.fmu.exitInitializationMode()
        x, rows = X0_II, []
        for k in range(skip, skip + 60):
            ctrl.set(dict(zip(IN, x, strict=True)))
            ctrl.fmu.doStep(start + k * H, H)
            rows.append(tuple(ctrl.get(U)))
            x = plant_step(x, rows[-1], H)
        samples, surprised = ctrl.fmu.getInteger([ctrl.vr["samples"], ctrl.vr["replans_surprised"]])
        return rows, ctrl.get(["plan_T"])[0], samples, surprised

    at0, t_end0, n0, s0 = run(0.0)
    at5, t_end5, n5, s5 = run(0.5)
    assert at5 == at0 and n5 == n0 == 60 and s5 == s0 == 0
    assert t_end5 == pytest.approx(0.5 + t_end0, abs=1e-12)
    _, _, n_late, s_late = run(0.0, skip=100)
    assert n_late == 160 and s_late >= 1  # its clock at the host's, and the stale plan caught at once
