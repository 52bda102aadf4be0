"""The time-series CSV: exactly what the csv module writes (FMI cross-check style), and it reads back."""

from __future__ import annotations

import csv
import io
import math

import numpy as np

from orchestrator.results import read_timeseries, write_timeseries


def test_the_csv_is_byte_for_byte_what_csv_writer_gives_and_reads_back(tmp_path) -> None:
    rng = np.random.default_rng(1)
    t = np.arange(50) * 1e-3
    columns = {"q[1]": rng.normal(size=50), "mode[1]": np.r_[np.zeros(25), np.ones(25)],
               "T_sync": np.full(50, math.nan)}
    columns["q[1]"][[3, 4, 5]] = (math.inf, -math.inf, -0.0)
    path = write_timeseries(tmp_path / "run.csv", t, columns)
    expected = io.StringIO(newline="")
    w = csv.writer(expected, quoting=csv.QUOTE_NONNUMERIC, lineterminator="\n")
    w.writerow(["time", *columns])
    for k in range(50):
        w.writerow([float(t[k]), *(float(columns[n][k]) for n in columns)])
    assert path.read_text() == expected.getvalue()
    names, data = read_timeseries(path)
    assert names == ["time", "q[1]", "mode[1]", "T_sync"]
    assert np.array_equal(data[:, 1], columns["q[1]"]) and np.isnan(data[:, 3]).all()
    assert math.copysign(1.0, data[5, 1]) == -1.0  # -0.0 survives
