"""FMI 2.0 semantics a strict host relies on: a start value is the default, so writing every parameter's start
value changes nothing; every declared min and max is accepted and just outside it is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from puma_plant.params import load_puma600

OK, ERROR = 0, 3


def _starts(md) -> dict[str, float | int | bool]:
    out = {}
    for v in md.modelVariables:
        if v.causality == "parameter" and v.start is not None:
            kind = {"Real": float, "Integer": int, "Boolean": lambda s: s in ("true", "1", True)}[v.type]
            out[v.name] = kind(v.start)
    return out


def _run(fmu, md, params: dict, inputs: dict[str, float], outputs: list[str]) -> list[list[float]]:
    fmu.initialize(params)
    rows = []
    for k in range(200):
        if inputs:
            fmu.set(inputs)
        fmu.fmu.doStep(k * 1e-3, 1e-3)
        rows.append(fmu.get(outputs))
    return rows


@pytest.mark.parametrize("which", ["plant", "controller"])
def test_writing_every_start_value_is_writing_none(which, make_plant, make_controller, plant_md, controller_md):
    md = plant_md if which == "plant" else controller_md
    make = make_plant if which == "plant" else make_controller
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    target = load_puma600().target  # the controller's default; 0.3 mrad off it is inside the hand-off box, so the
    # PI stage runs from the first sample and its gains decide u (start values 0 must mean "derive" there too)
    inputs = ({"u[1]": 10.0, "u[2]": -50.0, "u[3]": 5.0} if which == "plant"
              else {**{f"q[{j + 1}]": q + 3e-4 for j, q in enumerate(target)}, "qd[1]": 0.0, "qd[2]": 0.0,
                    "qd[3]": 0.0})
    quiet = _run(make(), md, {}, inputs, outputs)
    every = _run(make(), md, _starts(md), inputs, outputs)
    assert np.array_equal(np.array(every), np.array(quiet), equal_nan=True)  # bit for bit (NaN: plan_T under law 0)
    if which == "controller":  # the PI ran with derived gains in both: not the holding torque of zero gains
        assert quiet[-1][:3] != pytest.approx(quiet[0][:3], abs=1e-9)
    assert any(math.isfinite(v) for row in quiet for v in row)


@pytest.mark.parametrize("which", ["plant", "controller"])
def test_every_declared_bound_is_accepted_and_just_outside_it_refused(which, make_plant, make_controller, plant_md,
                                                                      controller_md):
    md = plant_md if which == "plant" else controller_md
    make = make_plant if which == "plant" else make_controller
    bounded = [v for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"
               and (v.min is not None or v.max is not None)]
    assert bounded
    for v in bounded:
        for bound, outside in ((v.min, -1), (v.max, +1)):
            if bound is None:
                continue
            b = float(bound)
            fmu = make()
            fmu.set({v.name: b})
            assert not fmu.logged(ERROR), (v.name, b, fmu.logged(ERROR))
            just = b + outside * max(abs(b), 1.0) * 1e-9
            assert fmu.status_of(lambda f=fmu, n=v.name, x=just: f.set({n: x})) == ERROR, (v.name, just)
            errors = fmu.logged(ERROR)
            assert errors and v.name in errors[-1] and "refused" in errors[-1], (v.name, just)
