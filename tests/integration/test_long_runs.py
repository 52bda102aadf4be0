"""A long run records to disk as it goes (orchestrator.cosim.recorder): the same recording, bit for bit, and no
files left behind."""

from __future__ import annotations

import tempfile

import numpy as np

from orchestrator import results, scenario
from orchestrator.cosim import master, recorder
from orchestrator.results import read_timeseries, write_timeseries
from orchestrator.runner import setup_for


def test_a_recording_kept_on_disk_is_the_one_kept_in_memory(fmus, tmp_path, monkeypatch) -> None:
    setup = setup_for(scenario.load("case-ii", ["run.end_time=0.3"]), fmus)
    in_memory = master.run(setup)
    spilled: list[int] = []
    real_spill = recorder.Recorder._spill

    def spill(self) -> None:
        spilled.append(sum(len(b) for _, _, b in self._blocks))
        real_spill(self)

    monkeypatch.setattr(recorder, "SPILL_BYTES", 1000)  # a few samples: every CHECK_EVERY samples it spills
    monkeypatch.setattr(recorder.Recorder, "_spill", spill)
    monkeypatch.setattr(recorder, "CHECK_EVERY", 16)
    monkeypatch.setattr(master, "CHECK_EVERY", 16)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    on_disk = master.run(setup)
    assert len(spilled) > 10 and max(spilled) < 16 * 200  # it went to disk during the run, 16 samples at a time
    assert list(on_disk.columns) == list(in_memory.columns)
    for name, column in in_memory.columns.items():
        assert np.array_equal(on_disk.columns[name], column), name
    assert isinstance(on_disk.columns["q[1]"], np.memmap)  # mapped, not read into memory
    assert not list(tmp_path.glob("nmtf-recording-*"))  # the files are gone (the mapping keeps the data)
    whole = write_timeseries(tmp_path / "whole.csv", in_memory.t, in_memory.columns)
    monkeypatch.setattr(results, "CSV_CHUNK", 7)  # written in chunks, from the mapped columns
    chunked = write_timeseries(tmp_path / "chunked.csv", on_disk.t, on_disk.columns)
    assert chunked.read_bytes() == whole.read_bytes()
    _, data = read_timeseries(chunked)
    assert data.shape == (len(in_memory.t), len(in_memory.columns) + 1)
