"""Writers for run results: time series as CSV (FMI cross-check style) and metrics as JSON.

Every file is written atomically (a temporary file in the same folder, then a rename): an interrupted write
leaves the previous file or none, never a truncated one.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO

import numpy as np

CSV_CHUNK = 65536  # rows converted at a time


def write_timeseries(path: Path, t: np.ndarray, columns: Mapping[str, np.ndarray]) -> Path:
    """CSV with a quoted header ("time", then the variable names as in the model descriptions), no units row."""
    names = list(columns)
    with atomic(path, newline="") as f:
        csv.writer(f, quoting=csv.QUOTE_NONNUMERIC, lineterminator="\n").writerow(["time", *names])
        for start in range(0, len(t), CSV_CHUNK):  # in chunks: a long run's columns may be mapped from disk
            stop = start + CSV_CHUNK
            data = np.column_stack([t[start:stop], *(np.asarray(columns[n][start:stop], dtype=float) for n in names)])
            # the rows exactly as csv.writer writes floats (repr, unquoted), joined directly: 1.6x faster
            f.writelines(",".join(map(repr, row)) + "\n" for row in data.tolist())
    return path


def read_timeseries(path: Path) -> tuple[list[str], np.ndarray]:
    """Header names and the data matrix of a CSV written by :func:`write_timeseries`."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f, quoting=csv.QUOTE_NONNUMERIC))
    return [str(n) for n in rows[0]], np.array(rows[1:], dtype=float)


def json_ready(value):
    """JSON has no NaN: write null there; numpy scalars become floats."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, data: Mapping) -> Path:
    with atomic(path) as f:
        f.write(json.dumps(json_ready(dict(data)), indent=2) + "\n")
    return path


def write_bytes(path: Path, data: bytes) -> Path:
    """``data`` into ``path`` atomically (its folder made if missing)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic(path, binary=True) as f:
        f.write(data)
    return path


UMASK = os.umask(0o022)  # the process's umask, read once (reading it means setting it) at import, then restored
os.umask(UMASK)


@contextlib.contextmanager
def atomic(path: Path, newline: str | None = None, binary: bool = False) -> Iterator[IO]:
    """A file (text, or ``binary``) that appears at ``path`` complete, or not at all (the folder is made if
    missing)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline=newline) as f:
            yield f
        os.chmod(tmp, 0o666 & ~UMASK)  # mkstemp makes it 0600: the mode any other file written here gets
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
