"""What the step benchmarks share: opening an FMU with fmpy, and the median / p99 line."""

from __future__ import annotations

import statistics
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def open_fmu(fmu_path: Path, unzipdir: Path, name: str) -> tuple[FMU2Slave, dict[str, int]]:
    """Extract and instantiate an FMU with fmpy (not initialized); its value references by name."""
    d = extract(str(fmu_path), unzipdir=str(unzipdir))
    md = read_model_description(d)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def summary(label: str, us: list[float], width: int = 64) -> str:
    """One table row: label, median and 99th percentile (µs) and the number of samples."""
    if len(us) < 2:
        return f"{label:<{width}} {'-':>8} {'-':>8} {len(us):>7}"
    q = statistics.quantiles(us, n=100)
    return f"{label:<{width}} {statistics.median(us):8.2f} {q[98]:8.2f} {len(us):>7}"
