"""``nmtf design-pi`` and the design-and-check step of ``nmtf run`` / ``nmtf sweep``, through the built FMUs."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
from nmtf_controller import nmtf
from puma_plant.params import load_puma600

from orchestrator import scenario
from orchestrator.cli import main
from orchestrator.cosim import master
from orchestrator.cosim.inprocess import run_inprocess
from orchestrator.design import design_for_scenario
from orchestrator.results import read_timeseries
from orchestrator.runner import setup_for

UPRIGHT_20MS = """name = "upright-20ms"
description = "case I's near-upright target sampled at 20 ms"
[move]
q0_deg = [60.0, -80.0, 80.0]
q_target_deg = [40.0, -90.0, 90.0]
[controller]
sample_period = 0.02
[run]
end_time = 0.3
"""


def _fmu_dir(fmus) -> str:
    return str(fmus["plant"].parent)


def test_design_pi_prints_and_writes_gains_poles_margins_and_a_verdict(tmp_path, capsys):
    assert main(["design-pi", "case-ii", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "kp (N m/rad)" in printed and "gain margin" in printed and "poles" in printed and "STABLE" in printed
    d = json.loads((tmp_path / "case-ii_pi_design.json").read_text())
    assert d["ok"] is True and d["sample_period"] == 0.001 and d["coupling"] == "gauss-seidel"
    assert set(d["parameters"]) == {"kp", "ki_p", "ki_v", "kd", "b_p", "b_v"}
    assert all(len(v) == 3 for v in d["parameters"].values())
    assert d["check"]["believed"]["spectral_radius"] < 1.0 and len(d["check"]["believed"]["poles"]) == 9
    assert all(m["gain_margin_up"] >= 2 for m in d["check"]["believed"]["margins"])


def test_design_pi_refuses_where_no_decentralised_design_exists(tmp_path, capsys):
    assert main(["design-pi", "case-i", "--sample-period", "0.02", "--out", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert "NO STABLE DECENTRALISED PI DESIGN" in out
    assert len(err.strip().splitlines()) == 1 and "NO STABLE DECENTRALISED PI DESIGN" in err
    assert json.loads((tmp_path / "case-i_pi_design.json").read_text())["ok"] is False


def test_run_refuses_a_failing_check_and_force_runs_it_loudly(fmus, tmp_path, capsys):
    path = tmp_path / "upright.toml"
    path.write_text(UPRIGHT_20MS)
    assert main(["run", str(path), "--out", str(tmp_path / "a"), "--fmus", _fmu_dir(fmus)]) == 1
    err = capsys.readouterr().err
    assert "PI check failed, run refused (--force runs it anyway)" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "a" / "upright-20ms.csv").exists()
    main(["run", str(path), "--out", str(tmp_path / "b"), "--fmus", _fmu_dir(fmus), "--force"])
    out, err = capsys.readouterr()
    assert "WARNING: --force" in err and "CHECK FAILED (forced)" in out
    assert (tmp_path / "b" / "upright-20ms.csv").exists()
    assert json.loads((tmp_path / "b" / "upright-20ms_pi_design.json").read_text())["ok"] is False


def test_run_sets_the_designed_gains_and_box_on_the_controller(fmus, tmp_path, capsys):
    s = scenario.load("case-ii")
    path = tmp_path / "short.toml"
    path.write_text('name = "short"\ndescription = "case II, 0.5 s"\n[move]\nq0_deg = [45.0, -30.0, 150.0]\n'
                    'q_target_deg = [0.0, -60.0, 210.0]\n[run]\nend_time = 0.5\n')
    assert main(["run", str(path), "--out", str(tmp_path), "--fmus", _fmu_dir(fmus)]) == 0
    assert "check passed" in capsys.readouterr().out
    metrics = json.loads((tmp_path / "short_metrics.json").read_text())
    assert metrics["error"] is None and metrics["pi_design"]["ok"] is True
    design = json.loads((tmp_path / "short_pi_design.json").read_text())
    # the co-simulation is the in-process loop under exactly these gains and this box
    p = design["parameters"]
    gains = nmtf.PIGains(*(tuple(p[k]) for k in ("kp", "ki_p", "ki_v", "kd")))
    arm = load_puma600()
    cfg = nmtf.default_config(arm, s.move.q_target, gains=gains, b_p=tuple(p["b_p"]), b_v=tuple(p["b_v"]))
    ref = run_inprocess(arm, arm, cfg, s.move.q0, s.move.qd0, 0.5)
    header, data = read_timeseries(tmp_path / "short.csv")
    cols = [header.index(n) for n in ("q[1]", "q[2]", "q[3]")]
    np.testing.assert_allclose(data[:, cols], ref.q, atol=1e-9)
    assert np.any(ref.mode == nmtf.PI)


def test_sweep_shows_the_refused_point(fmus, tmp_path, capsys):
    path = tmp_path / "dt.toml"
    path.write_text(UPRIGHT_20MS.replace("sample_period = 0.02\n", "").replace("end_time = 0.3", "end_time = 0.2")
                    + '[sweep]\n"controller.sample_period" = [0.005, 0.02]\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "1", "--fmus", _fmu_dir(fmus)]) == 1
    err = capsys.readouterr().err
    assert "controller.sample_period=0.02: PI check failed" in err
    assert "error: controller.sample_period=0.005" not in err
    lines = (tmp_path / "out" / "upright-20ms_table.md").read_text().splitlines()
    assert lines[0].startswith("## upright-20ms: ") and lines[2].startswith("Fixed: controller.lam=")
    rows = [line for line in lines if line.startswith(("| 0 | controller.", "| 1 | controller."))]
    assert "PI check failed" not in rows[0] and "PI check failed" in rows[1]


def test_cosimulation_started_in_the_box_comes_to_rest_without_saturating(fmus, tmp_path):
    s = scenario.load("case-i")
    d = design_for_scenario(s)
    assert d.ok
    signs = (1.0, -1.0, 1.0)
    q0 = tuple(q + 0.9 * g * b for q, g, b in zip(d.q_target, signs, d.b_p, strict=True))
    qd0 = tuple(0.9 * g * b for g, b in zip(signs, d.b_v, strict=True))
    s = replace(s, move=replace(s.move, q0=q0, qd0=qd0), run=replace(s.run, end_time=1.2))
    rec = master.run(setup_for(s, fmus, d.gains, (d.b_p, d.b_v)))
    assert rec.error is None
    assert np.all(rec.column_block("mode") == nmtf.PI)
    assert np.all(np.abs(rec.column_block("u")) < np.array(load_puma600().u_max))
    tail = rec.t > 1.0
    assert np.all(np.abs(rec.column_block("q")[tail] - np.array(d.q_target)) < math.radians(0.01))
    assert np.all(np.abs(rec.column_block("qd")[tail]) < 1e-3)
