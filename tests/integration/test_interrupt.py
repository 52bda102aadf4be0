"""Ctrl-C: inside an FMU's call it is logged and refused, never fmi2Fatal (which crashed long-lived hosts after
three); in `nmtf run` it stops within a second with one line, status 130 and no results that look complete."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from nmtf_fmi.slave import INTERRUPTED
from puma_plant.fmu import PumaPlant


def _as_in_a_terminal() -> None:
    """SIGINT as a terminal's process has it: a test runner started in the background has it ignored, which its
    children would inherit (and Python then never raises KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _initialized() -> PumaPlant:
    slave = PumaPlant(instance_name="interrupt")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def test_an_interrupt_inside_do_step_is_refused_logged_and_the_state_kept(monkeypatch) -> None:
    slave = _initialized()
    logged = []
    monkeypatch.setattr(slave, "log", lambda msg, status=None, **_: logged.append(msg))
    before = slave._x
    original = type(slave).step

    def interrupted(self, t, h):
        raise KeyboardInterrupt

    for _ in range(5):  # pythonfmu's Fatal path crashed the process after three of these
        monkeypatch.setattr(type(slave), "step", interrupted)
        assert slave.do_step(0.0, 1e-3) is False  # fmi2Discard, not an exception into pythonfmu
    assert logged and all(INTERRUPTED in m for m in logged) and "doStep at t = 0.0 s" in logged[-1]
    assert slave._x == before
    monkeypatch.setattr(type(slave), "step", original)
    assert slave.do_step(0.0, 1e-3) is False and INTERRUPTED in logged[-1]  # not lost: pending until fmi2Reset
    fresh = _initialized()  # what fmi2Reset gives: pythonfmu makes the instance again
    assert fresh.do_step(0.0, 1e-3) is True and fresh._x != before


def test_an_interrupt_in_a_getter_is_not_swallowed(monkeypatch) -> None:
    """The fast path's fallback used to catch it and carry on: the interrupt was lost and the run went on."""
    slave = _initialized()
    refs = {v.name: vr for vr, v in slave.vars.items()}
    class Interrupting:
        def __getitem__(self, _key):
            raise KeyboardInterrupt

    monkeypatch.setattr(slave, "_interrupting", Interrupting(), raising=False)
    monkeypatch.setattr(slave, "_plan", lambda *_: (("_interrupting", 0, 2),))  # the fast path, interrupted
    assert slave.get_real([refs["q[1]"], refs["q[2]"]]) == list(slave._x[:2])  # the general path's values
    assert INTERRUPTED in slave._pending["interrupt"]
    monkeypatch.undo()
    assert slave.do_step(0.0, 1e-3) is False


def test_an_interrupt_inside_a_parameter_setter_is_a_refusal_not_a_crash(monkeypatch) -> None:
    slave = PumaPlant(instance_name="interrupt")
    refs = {v.name: vr for vr, v in slave.vars.items()}
    monkeypatch.setattr(type(slave), "payload_changed", lambda self: (_ for _ in ()).throw(KeyboardInterrupt()))
    slave.set_real([refs["payload.mass"]], [1.0])  # does not raise
    assert "KeyboardInterrupt" in slave._pending["payload.mass"]


def test_nmtf_run_stops_on_ctrl_c_within_a_second_with_status_130(fmus: dict[str, Path], tmp_path: Path) -> None:
    long = tmp_path / "long.toml"
    long.write_text('name = "long"\ndescription = "a long hold"\n[move]\nq0_deg = [45.0, -30.0, 150.0]\n'
                    'q_target_deg = [0.0, -60.0, 210.0]\n[run]\nend_time = 300.0\n')
    out = tmp_path / "out"
    command = [sys.executable, "-m", "orchestrator.cli", "run", str(long), "--out", str(out), "--fmus",
               str(fmus["plant"].parent)]
    started = time.perf_counter()  # how long this machine, as loaded now, takes to start a run and finish a tiny one
    subprocess.run([*command[:4], f"{long}", "--set", "run.end_time=0.01", "--out", str(tmp_path / "tiny"),
                    *command[-2:]], check=True, capture_output=True, timeout=120)
    startup = time.perf_counter() - started
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_as_in_a_terminal)
    time.sleep(startup + 3.0)  # inside the 300 s simulation (tens of seconds of wall time), past its start
    sent = time.perf_counter()
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C reaches the whole process group
    _, err = proc.communicate(timeout=30)
    took = time.perf_counter() - sent
    assert proc.returncode == 130, err[-2000:]
    assert "nmtf run: interrupted at t = " in err and "Traceback" not in err
    assert took < 1.0
    assert not (out / "long.csv").exists() and not (out / "long_metrics.json").exists()


def test_each_fmus_messages_reach_its_own_log_and_its_refusal_names_it(fmus: dict[str, Path], caplog) -> None:
    """fmpy's logger proxy is global: a plant message used to land in the controller's log ("no message
    logged" for the plant that refused)."""
    from orchestrator import scenario
    from orchestrator.cosim import master
    from orchestrator.runner import setup_for

    setup = setup_for(scenario.load("case-ii"), fmus)
    bad = master.CoSimSetup(**{**setup.__dict__, "plant_params": {**setup.plant_params, "payload.offset": 5.0},
                               "end_time": 0.01})
    with caplog.at_level("ERROR", logger="orchestrator.fmu"):
        rec = master.run(bad)
    assert rec.error.startswith("plant FMU (PumaPlant.fmu) refused fmi2SetReal at t = 0 s (status Error)")
    assert "payload.offset = 5.0 refused" in rec.error and "no message logged" not in rec.error
    lines = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("plant: payload.offset = 5.0 refused") for m in lines)
    assert not any(m.startswith("controller: payload.offset") for m in lines)


def _sweep_process(fmus: dict[str, Path], tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    sweep = tmp_path / "long-sweep.toml"
    sweep.write_text('name = "long-sweep"\ndescription = "long points"\n[move]\nq0_deg = [45.0, -30.0, 150.0]\n'
                     'q_target_deg = [0.0, -60.0, 210.0]\n[run]\nend_time = 200.0\n'
                     '[sweep]\n"controller.lam" = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "sweep", str(sweep), "--out", str(out),
                             "--workers", "2", "--fmus", str(fmus["plant"].parent)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=_as_in_a_terminal)
    return proc, out


def _group_gone(pgid: int, within: float) -> bool:
    end = time.perf_counter() + within
    while time.perf_counter() < end:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_sigterm_to_a_sweep_stops_its_workers_and_exits_within_5_s(fmus: dict[str, Path], tmp_path: Path) -> None:
    proc, out = _sweep_process(fmus, tmp_path)
    time.sleep(6.0)  # the workers are inside their first 60 s points
    sent = time.perf_counter()
    proc.terminate()  # SIGTERM to the parent only, as a scheduler or `kill` sends it
    _, err = proc.communicate(timeout=30)
    assert time.perf_counter() - sent < 5.0
    assert proc.returncode == 130, err[-2000:]
    assert "nmtf sweep: terminated (SIGTERM)" in err and "points kept in" in err
    assert _group_gone(proc.pid, 5.0)  # no worker left running and writing
    import json

    kept = sorted((out / "points").glob("*/point-*.json")) if (out / "points").exists() else []
    assert len(kept) < 6 and all(json.loads(p.read_text())["fingerprint"] for p in kept)  # finished ones, whole
    assert not list(out.rglob(".point-*"))  # no half-written file


def test_ctrl_c_to_a_sweep_stops_it_and_its_workers_within_5_s(fmus: dict[str, Path], tmp_path: Path) -> None:
    proc, out = _sweep_process(fmus, tmp_path)
    time.sleep(6.0)
    sent = time.perf_counter()
    os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the parent and its workers
    _, err = proc.communicate(timeout=30)
    assert time.perf_counter() - sent < 5.0
    assert proc.returncode == 130 and "nmtf sweep: " in err and "interrupted" in err, err[-2000:]
    assert _group_gone(proc.pid, 5.0)
    points = out / "points"
    kept = {p.name: p.stat().st_mtime_ns for p in points.glob("*/point-*.json")} if points.exists() else {}
    assert len(kept) < 6
    assert f"{len(kept)} of 6 points kept in {out}; rerun the same command to resume" in err, err[-2000:]
    assert "no results written" not in err  # what was said when finished points had been kept (issue 29)


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def test_the_workers_of_a_killed_sweep_die_with_it(tmp_path) -> None:
    """Issue 32 H5: kill -9 of `nmtf sweep --workers 2` left both workers running for good (parent 1, ~140 MB
    each); they now ask the kernel for SIGKILL when their parent dies."""
    parent = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "sweep", "random-200", "--workers", "2",
                               "--out", str(tmp_path / "study")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline, workers = time.monotonic() + 120, []
        while time.monotonic() < deadline and len(workers) < 2 and parent.poll() is None:
            time.sleep(0.2)
            workers = [p for p in _children(parent.pid) if "python" in Path(f"/proc/{p}/cmdline").read_bytes().decode()]
        assert len(workers) >= 2, "the sweep never started its workers"
    finally:
        parent.kill()
        parent.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(Path(f"/proc/{w}").exists() for w in workers):
        time.sleep(0.1)
    alive = [w for w in workers if Path(f"/proc/{w}").exists()
             and "Z" not in (Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1].split()[0])]
    assert alive == [], f"workers {alive} outlived their killed parent"


def test_cancelling_a_study_stops_its_pool_workers_and_no_other_child_process() -> None:
    """ProcessEngine.cancel terminated every child process of the caller (multiprocessing.active_children): a
    process the caller had started for itself died with the study's workers."""
    import multiprocessing

    from orchestrator.cosim.fmu_cache import FmuCache
    from orchestrator.study.engines import ProcessEngine

    bystander = multiprocessing.get_context("fork").Process(target=time.sleep, args=(60.0,), daemon=True)
    bystander.start()
    try:
        engine = ProcessEngine({}, 2, FmuCache())
        running = [engine._pool.submit(time.sleep, 60.0) for _ in range(2)]
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(f.running() for f in running):
            time.sleep(0.05)
        workers = list(engine._pool._processes.values())
        assert len(workers) == 2 and all(w.is_alive() for w in workers)
        engine.cancel(running)
        assert not any(w.is_alive() for w in workers)
        assert bystander.is_alive()
    finally:
        bystander.kill()
        bystander.join(5.0)
