"""The batched get/set fast paths of ``nmtf_fmi.TableSlave`` agree with the per-variable path, for any order and
mix of references (plain elements, computed outputs, parameters), and never bypass a parameter's checks."""

from __future__ import annotations

import itertools
import math

import pytest
from puma_plant.fmu import PumaPlant


@pytest.fixture
def plant() -> PumaPlant:
    slave = PumaPlant(instance_name="unit")  # no resources: a class used outside an FMU
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    slave.set_real(_refs(slave, "u[1]", "u[2]", "u[3]"), [10.0, -20.0, 5.0])
    assert slave.do_step(0.0, 1e-3)
    return slave


def _refs(slave: PumaPlant, *names: str) -> list[int]:
    by_name = {v.name: vr for vr, v in slave.vars.items()}
    return [by_name[n] for n in names]


def _one_by_one(slave: PumaPlant, refs: list[int]) -> list[float]:
    return [float(slave.vars[vr].getter()) for vr in refs]


NAMES = ["q[1]", "q[2]", "q[3]", "qd[1]", "qd[2]", "qd[3]", "qdd[2]", "u[1]", "u[3]", "u_applied[1]",
         "payload.mass", "q0[2]", "energy.kinetic"]


@pytest.mark.parametrize("names", [NAMES, NAMES[::-1], ["qd[3]", "q[1]", "qd[1]"], ["q[2]", "q[3]", "qd[1]"],
                                   *itertools.combinations(NAMES[:7], 3)])
def test_get_real_of_any_mix_equals_the_per_variable_getters(plant: PumaPlant, names) -> None:
    refs = _refs(plant, *names)
    for _ in range(2):  # the first call builds the plan, the second uses it
        got = plant.get_real(refs)
        assert isinstance(got, list) and got == _one_by_one(plant, refs)


def test_set_real_of_inputs_in_any_order_stores_each_value_where_it_belongs(plant: PumaPlant) -> None:
    refs = _refs(plant, "u[3]", "u[1]", "u[2]")
    plant.set_real(refs, [3.0, 1.0, 2.0])
    assert plant.get_real(_refs(plant, "u[1]", "u[2]", "u[3]")) == [1.0, 2.0, 3.0]
    plant.set_real(refs, [6.0, 4.0, 5.0])  # the remembered plan
    assert plant._u == [4.0, 5.0, 6.0]


def test_a_parameter_in_the_batch_still_goes_through_its_checks(plant: PumaPlant) -> None:
    refs = _refs(plant, "u[1]", "u_max[1]")
    before = plant.get_real(_refs(plant, "u_max[1]"))
    plant.set_real(refs, [7.0, -1.0])  # u_max must be > 0, and it is fixed after initialization anyway
    assert plant.get_real(_refs(plant, "u[1]", "u_max[1]")) == [7.0, *before]
    assert "u_max[1]" in plant._pending
    assert not plant.do_step(1e-3, 1e-3)  # refused until the value is fixed or the FMU reset


def test_outputs_are_never_written_by_the_fast_path(plant: PumaPlant) -> None:
    q_ref = _refs(plant, "q[1]")
    before = plant.get_real(q_ref)
    plant.set_real(q_ref, [math.pi])
    assert plant.get_real(q_ref) == before and "q[1]" in plant._pending


def test_get_integer_of_a_reference_that_is_no_integer_logs_and_gives_zero(plant: PumaPlant) -> None:
    plant.log_queue.clear()
    assert plant.get_integer(_refs(plant, "q[1]")) == [0]
    assert any("value reference 0 is no Integer variable of this FMU" in m.msg for m in plant.log_queue)


def test_nothing_raises_out_of_the_fast_paths_where_an_attribute_is_not_what_the_plan_expects(plant) -> None:
    refs = _refs(plant, "u[1]", "u[2]", "u[3]")
    plant.set_real(refs, [1.0, 2.0, 3.0])  # the plan is remembered
    plant._u = (1.0, 2.0, 3.0)  # not a list: slices cannot be assigned
    plant.set_real(refs, [4.0, 5.0, 6.0])  # refused by the general path, naming the variable; no exception
    assert "u[1]" in plant._pending and "TypeError" in plant._pending["u[1]"]
    plant._y = None  # not a sequence: the getters of q, qd (the reported state) fail
    assert all(math.isnan(v) for v in plant.get_real(_refs(plant, "q[1]", "q[2]")))


def _no_general_path(slave) -> None:
    def refuse(*_args):
        raise AssertionError("the general path ran: the fast path did not take this request")

    slave._set_many = refuse


@pytest.mark.parametrize("names", [["u[2]", "u[1]"], ["u[3]", "u[1]", "u[2]"], ["u[2]", "u[3]"]])
def test_set_real_takes_the_fast_path_for_runs_that_start_anywhere(plant: PumaPlant, names) -> None:
    """Runs that do not start at element 0, or come out of order: each value lands where it belongs, without the
    general path (which would hide a slicing slip by doing the work again)."""
    _no_general_path(plant)
    values = [float(10 + k) for k in range(len(names))]
    plant.set_real(_refs(plant, *names), values)
    assert len(plant._u) == 3
    for name, v in zip(names, values, strict=True):
        assert plant._u[int(name[2]) - 1] == v


@pytest.mark.parametrize("names", [["q[1]", "qd[2]"], ["qd[1]", "q[2]"], ["qd[2]", "qd[3]", "q[1]"]])
def test_runs_of_two_inputs_side_by_side_are_not_merged(names) -> None:
    """The controller's q and qd: qd[1] then q[2] are consecutive elements of two lists, two runs, not one."""
    from nmtf_controller.fmu import NmtfController

    slave = NmtfController(instance_name="unit")
    by_name = {v.name: vr for vr, v in slave.vars.items()}
    _no_general_path(slave)
    values = [float(k + 1) for k in range(len(names))]
    slave.set_real([by_name[n] for n in names], values)
    for name, v in zip(names, values, strict=True):
        attr, j = ("_qd" if name.startswith("qd") else "_q"), int(name[-2]) - 1
        assert getattr(slave, attr)[j] == v and len(getattr(slave, attr)) == 3


def test_a_step_advances_the_time_and_a_refused_one_does_not(plant: PumaPlant) -> None:
    assert plant._time == pytest.approx(1e-3)  # the fixture's one step from 0
    assert plant.do_step(1e-3, 2e-3) and plant._time == pytest.approx(3e-3)
    assert not plant.do_step(3e-3, -1.0) and plant._time == pytest.approx(3e-3)


def test_an_error_caught_in_a_call_is_not_taken_for_an_interrupt(plant: PumaPlant) -> None:
    plant._u = (1.0, 2.0, 3.0)  # slices cannot be assigned: a TypeError inside set_real
    plant.set_real(_refs(plant, "u[1]"), [4.0])
    assert "u[1]" in plant._pending and "interrupt" not in plant._pending


def test_outside_pythonfmus_wrapper_logged_messages_are_left_alone(plant: PumaPlant) -> None:
    """The leak fix releases references only under pythonfmu 0.7's C++ wrapper, which takes them; a Python host
    (these tests, or any caller of the class) keeps its messages as Python made them."""
    plant.log("a message")
    plant.log_queue.clear()
    plant.log("another")
    assert plant._sent == [] and not plant._wrapped


def test_pythonfmus_repeated_resources_entry_is_dropped_but_its_first_kept(monkeypatch) -> None:
    from nmtf_fmi import slave

    monkeypatch.setattr(slave.sys, "path", ["/a", "/res", "/b", "/res", "/c", "/res"])
    slave._drop_repeated_path("/res")
    assert slave.sys.path == ["/a", "/res", "/b", "/c"]


def test_the_fmus_python_floor_is_the_probes() -> None:
    """The FMU's own check and the native loader's probe (which runs before any of our code) agree."""
    from nmtf_fmi import slave

    from orchestrator.export import python_probe

    assert slave.MIN_PYTHON == python_probe.MIN_VERSION


def test_the_requirements_line_names_the_python_floor_and_every_requirement() -> None:
    from nmtf_controller.fmu import NmtfController
    from nmtf_fmi import slave

    line = NmtfController.requirements_line()
    assert line.startswith(f"runs in CPython >= {slave.MIN_PYTHON[0]}.{slave.MIN_PYTHON[1]} with numpy")
    assert "3.10" in line and all(r in line for r in NmtfController.requirements)
    assert all(f"{r} for {why}" in line for r, why in NmtfController.optional_requirements)


def test_a_python_whose_pip_refuses_is_told_of_the_distributions_package_or_a_venv(tmp_path, monkeypatch) -> None:
    """Issue 31: the advice '/usr/bin/python3 -m pip install ...' fails on Debian 12 (externally-managed-environment,
    PEP 668). Such a Python is told to use the distribution's package or a venv, and how to point the FMU at it."""
    from orchestrator.export import python_probe

    needs = tmp_path / "requirements.txt"
    needs.write_text("nmtf-no-such-package>=1\n")
    monkeypatch.setattr(python_probe, "externally_managed", lambda: True)
    said = python_probe.problem(str(needs))
    assert "PEP 668" in said and "-m venv ENV && ENV/bin/pip install 'nmtf-no-such-package>=1'" in said
    assert "NMTF_FMU_PYTHON=ENV/bin/python" in said and "apt install" in said
    monkeypatch.setattr(python_probe, "externally_managed", lambda: False)
    assert "-m pip install 'nmtf-no-such-package>=1'" in python_probe.problem(str(needs))


def test_a_venv_is_never_externally_managed() -> None:
    import sys

    from orchestrator.export import python_probe

    if sys.prefix == sys.base_prefix:
        pytest.skip("this test runs where the tests run in a venv (CI's, and the README's)")
    assert python_probe.externally_managed() is False
