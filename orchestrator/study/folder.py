"""A study's folder: where each point's summary and files lie, the fingerprint that tells a finished point from one
to run again, and the token by which a worker knows it sees the folder itself.

Each finished point is written at once to ``<out>/points/NNNN/point-NNNNNNN.json`` (with its assignment and a
fingerprint of the point's scenario and of the code that ran it) and its run's files beside it, so an interrupted
study keeps what it finished and a rerun into the same folder only runs what is missing; a point run with other
settings or other code, or that failed, is run again.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import secrets
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import disk_cache, results
from ..scenario import Scenario


def code_digest() -> str:
    """sha256 of the code a point runs: one point in a worker (the runner, the master, the verdict, ...) and both
    FMUs' classes, each with what it imports (``disk_cache.code_digest``).

    Returns
    -------
    str
        The hex digest.
    """
    return disk_cache.code_digest(("orchestrator.study.point", "puma_plant.fmu", "nmtf_controller.fmu"))


def fingerprint(point: Scenario, code: str) -> str:
    """What tells a finished point from one to run again: the point's identity and the code that ran it.

    Parameters
    ----------
    point : Scenario
        One point of the study (only its ``identity()`` counts: not its description or source).
    code : str
        :func:`code_digest`, with the settings that change a point's results (``run_sweep``: force, optimum).

    Returns
    -------
    str
        sha256 hex digest.
    """
    return hashlib.sha256(f"{point.identity()!r}|{code}".encode()).hexdigest()


def point_file(out_dir: Path, index: int) -> Path:
    """Point ``index``'s summary: ``points/<index // 1000>/point-<index>.json``, zero-padded so that a million
    points sort and no folder holds more than a thousand.

    Parameters
    ----------
    out_dir : Path
        The study's folder.
    index : int
        The point's index in the study, 0-based.

    Returns
    -------
    Path
        The file's path (nothing is made).
    """
    return out_dir / "points" / f"{index // 1000:04d}" / f"point-{index:07d}.json"


def point_folder(out_dir: Path, index: int) -> Path:
    """The folder of point ``index``'s run files, beside its summary (:func:`point_file`).

    Parameters
    ----------
    out_dir : Path
        The study's folder.
    index : int
        The point's index in the study, 0-based.

    Returns
    -------
    Path
        ``points/<index // 1000>/point-<index>`` (nothing is made).
    """
    return point_file(out_dir, index).with_suffix("")


def load_done(out_dir: Path, index: int, assignment: dict[str, Any], print_: str) -> dict[str, Any] | None:
    """A finished point from an earlier run, if it is the same point, ran the same code and had no error.

    Parameters
    ----------
    out_dir : Path
        The study's folder.
    index : int
        The point's index in the study, 0-based.
    assignment : dict
        The point's values of the swept keys (and its random move), as this run makes it.
    print_ : str
        The point's :func:`fingerprint` in this run.

    Returns
    -------
    dict or None
        The recorded summary; None where there is none, it differs, it failed, or the file is not a point's
        summary (that with a warning on stderr).
    """
    path = point_file(out_dir, index)
    if not path.is_file():
        return None
    try:
        done = json.loads(path.read_text())
        problem = None if isinstance(done, dict) else f"it holds a JSON {type(done).__name__}, not a point's summary"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        done, problem = None, f"it cannot be read ({type(exc).__name__}: {exc})"
    if problem is None and not {"assignment", "fingerprint", "error", "metrics"} <= set(done):
        problem = f"it lacks {', '.join(sorted({'assignment', 'fingerprint', 'error', 'metrics'} - set(done)))}"
    if problem is not None:
        print(f"nmtf sweep: warning: {path}: not a point file ({problem}); the point runs again", file=sys.stderr)
        return None
    same = done.get("assignment") == json.loads(json.dumps(assignment)) and done.get("fingerprint") == print_
    return done if same and done.get("error") is None else None


def record(out_dir: Path, index: int, summary: dict[str, Any], files: dict[str, bytes]) -> None:
    """A finished point: the files its run wrote into its folder (those its worker did not write there itself),
    then its summary (which marks it done). A temporary left by an attempt killed mid-write goes.

    Parameters
    ----------
    out_dir : Path
        The study's folder.
    index : int
        The point's index in the study, 0-based.
    summary : dict
        The point's summary, with its ``fingerprint`` and ``index``.
    files : dict of str to bytes
        File name -> content of the files still to write ({} where the worker wrote them).
    """
    folder = point_folder(out_dir, index)
    write_files(folder, files)
    for stray in folder.glob(".*"):
        stray.unlink(missing_ok=True)
    results.write_json(point_file(out_dir, index), summary)


def iter_summaries(out_dir: Path, s: Scenario) -> Iterator[dict[str, Any]]:
    """The summaries of a finished study, in study order, read one at a time from its point files.

    Parameters
    ----------
    out_dir : Path
        The study's folder.
    s : Scenario
        The study (its number of points).

    Yields
    ------
    dict
        One point's summary; a point without a file is skipped.

    Raises
    ------
    json.JSONDecodeError
        A point file that is not JSON (where :func:`load_done` would warn and run the point again).
    """
    for i in range(s.n_points()):
        path = point_file(out_dir, i)
        if path.is_file():
            yield json.loads(path.read_text())


@dataclass(frozen=True)
class StudyFolder:
    """A study's folder as the parent names it, and a token the parent wrote into it for this run. A worker that
    reads the same token there sees the folder, and writes its points' files into it itself, rather than send
    them back through Dask (slower: docs/performance.md, "Dask")."""

    path: str
    token: str

    NAME = ".nmtf-study-token"  # in the study's folder while the study runs

    @classmethod
    def create(cls, out_dir: Path) -> StudyFolder:
        """A new token for this run, written into ``out_dir`` (made if missing).

        Parameters
        ----------
        out_dir : Path
            The study's folder.

        Returns
        -------
        StudyFolder
            The folder's resolved path and the token.
        """
        token = secrets.token_hex(16)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / cls.NAME).write_text(token)
        return cls(str(out_dir.resolve()), token)

    @classmethod
    @contextlib.contextmanager
    def during(cls, out_dir: Path) -> Iterator[StudyFolder]:
        """The study's folder with its token, removed when the study ends however it ends.

        Parameters
        ----------
        out_dir : Path
            The study's folder (made if missing).

        Yields
        ------
        StudyFolder
            The folder and this run's token (:meth:`create`).
        """
        study = cls.create(out_dir)
        try:
            yield study
        finally:
            study.remove()

    def remove(self) -> None:
        """The token file goes, if it still holds this run's token (another run's is left); an OSError is ignored."""
        with contextlib.suppress(OSError):
            if (Path(self.path) / self.NAME).read_text() == self.token:
                (Path(self.path) / self.NAME).unlink()

    def visible(self) -> bool:
        """Whether this process sees the folder (asked once per process and study).

        Returns
        -------
        bool
            True where the token file at ``path`` holds ``token``.
        """
        if self not in _VISIBLE:
            try:
                _VISIBLE[self] = (Path(self.path) / self.NAME).read_text() == self.token
            except OSError:
                _VISIBLE[self] = False
        return _VISIBLE[self]

    def point_folder(self, index: int) -> Path:
        """The folder of point ``index``'s run files in this study (:func:`point_folder`).

        Parameters
        ----------
        index : int
            The point's index in the study, 0-based.

        Returns
        -------
        Path
            The folder (nothing is made).
        """
        return point_folder(Path(self.path), index)


_VISIBLE: dict[StudyFolder, bool] = {}


def write_files(folder: Path, files: dict[str, bytes]) -> None:
    """A point's files into its folder, each whole or not at all (``results.write_bytes``: a hidden temporary
    renamed into place).

    Parameters
    ----------
    folder : Path
        The point's folder (made if missing).
    files : dict of str to bytes
        File name -> content.
    """
    for name, data in files.items():
        results.write_bytes(folder / name, data)
