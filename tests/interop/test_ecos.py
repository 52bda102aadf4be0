"""A third host: Ecos (PyPI ``ecospy``, a C++ co-simulation engine) runs the archive of ``nmtf export-ssp``, and its
trajectory equals ``orchestrator.cosim.master``'s jacobi run with the archive's parameter bindings to 1e-12.

Ecos steps every FMU over the same interval and then moves the outputs along the connections, a jacobi master
(the plant holds the torque of the previous sample), and it gives the controller the plant's initial outputs before
``exitInitializationMode``. It reads neither the OSP step nor the stop time, and applies a parameter set only when
asked for it by name, so the test reads all three from the archive (``baseStepSize``, the DefaultExperiment's
``stopTime``, the components' parameter set ``scenario``) and hands them to Ecos.

Each archive runs twice:
- ``in-process``: the archive as it is. Ecos loads ``resources/*.fmu`` into this process (its own FMI loader), where
  they run in this Python.
- ``proxyfmu``: the same archive with the two ``source`` attributes prefixed ``proxyfmu://localhost?file=`` (nothing
  else changed), Ecos's way of asking for remoting: each FMU runs in a ``proxyfmu`` process of its own, a C++ host,
  where our native loader starts the Python that built the FMUs.

An FMU whose Python lacks numpy does not fail there: Ecos reports success and every value reads 0. So the test checks
the values, never just a status.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd
from hosts import ssp_bindings

from orchestrator import scenario
from orchestrator.cli import main
from orchestrator.cosim import master
from orchestrator.export.ssp import NS

TOL = 1e-12  # rad and N m, absolute
PROXY = "proxyfmu://localhost?file="
MODES = ("in-process", "proxyfmu")


def _proxied(ssp: Path) -> Path:
    """A copy of ``ssp`` whose components name their FMUs ``proxyfmu://localhost?file=resources/...``."""
    out = ssp.with_name(f"{ssp.stem}-proxyfmu.ssp")
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "SystemStructure.ssd":
                proxied = data.replace(b'source="resources/', f'source="{PROXY}resources/'.encode())
                assert proxied.count(PROXY.encode()) == 2
                data = proxied
            zout.writestr(item, data)
    return out


@pytest.fixture(scope="module", params=["case-i", "case-ii-plus"])
def loop(request: pytest.FixtureRequest, fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    """``nmtf export-ssp`` of a shipped scenario with the session's FMUs, what the archive says (step, end time,
    parameter set), a proxied copy of it, and our master's jacobi run with the archive's bindings."""
    name = request.param
    out = tmp_path_factory.mktemp("ecos") / f"{name}.ssp"
    assert main(["export-ssp", name, "--out", str(out), "--fmus", str(Path(fmus["plant"]).parent)]) == 0
    ssd = read_ssd(str(out))
    with zipfile.ZipFile(out) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    experiment = root.find("ssd:DefaultExperiment", NS)
    end = float(experiment.get("stopTime"))
    step = float(experiment.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
                 .get("baseStepSize"))
    (pset,) = {p.get("name") for p in root.iterfind(".//ssv:ParameterSet", NS)}
    setup = master.CoSimSetup(plant_fmu=fmus["plant"], controller_fmu=fmus["controller"],
                              plant_params=ssp_bindings(ssd, "plant"),
                              controller_params=ssp_bindings(ssd, "controller"),
                              sample_period=step, end_time=end, coupling="jacobi")
    rec = master.run(setup)
    assert rec.error is None
    n = round(end / step)
    assert rec.t.size == n + 1
    return {"name": name, "in-process": out, "proxyfmu": _proxied(out), "end": end, "step": step, "n": n,
            "parameter_set": pset, "rec": rec, "controller": setup.controller_params}


def _ecos_run(ecos, ssp: Path, step: float, n: int, parameter_set: str) -> dict[str, np.ndarray]:
    """Ecos's run of ``ssp``, sampled after each of ``n`` steps: the plant's q and u_applied (the torque it held
    over the step) and the controller's u (what it gives the plant for the next step)."""
    names = {"q": "plant::q[{}]", "u_applied": "plant::u_applied[{}]", "u": "controller::u[{}]"}
    got: dict[str, list] = {key: [] for key in names}
    with ecos.EcosSimulation(ssp_path=str(ssp), step_size=step) as sim:
        assert sim.init(parameter_set=parameter_set)
        for _ in range(n):
            sim.step()
            for key, name in names.items():
                got[key].append([sim.get_real(name.format(j)) for j in (1, 2, 3)])
        t_end = sim.get_time()
        sim.terminate()
    assert t_end == pytest.approx(n * step, abs=1e-9)
    return {key: np.array(v) for key, v in got.items()}


@pytest.mark.parametrize("mode", MODES)
def test_ecos_runs_the_ssp_as_our_jacobi_master(ecospy, loop: dict, mode: str, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    rec, n = loop["rec"], loop["n"]
    monkeypatch.chdir(tmp_path)  # each proxyfmu process writes logs/<instance>.txt into the working directory
    got = _ecos_run(ecospy, loop[mode], loop["step"], n, loop["parameter_set"])
    if mode == "proxyfmu":  # each FMU was served by a proxyfmu process of its own
        for instance in ("plant", "controller"):
            assert "Serving proxy" in (tmp_path / "logs" / f"{instance}.txt").read_text()
    q0 = rec.column_block("q")[0]
    assert np.abs(got["q"]).max() > 0 and np.abs(got["u_applied"]).max() > 0, (
        "Ecos returned zeros: the FMUs did not run (a Python without numpy in the proxy?)")
    dq = np.abs(got["q"] - rec.column_block("q")[1:]).max()            # q(t_k+1)
    du = np.abs(got["u_applied"] - rec.column_block("u")[:n]).max()    # the torque held over [t_k, t_k+1]
    du_next = np.abs(got["u"][:-1] - rec.column_block("u")[1:n]).max()  # the controller's u at t_k+1
    assert dq <= TOL and du <= TOL and du_next <= TOL, (dq, du, du_next)
    assert float(np.abs(got["q"][-1] - q0).max()) > 0.1  # the arm did move
    target = np.array(scenario.load(loop["name"]).move.q_target)
    assert float(np.abs(got["q"][-1] - target).max()) < math.radians(0.05)  # and came to its target
    if loop["name"] == "case-ii-plus":
        assert loop["controller"]["law"] == 1 and rec.final["replans"] > 0
