"""The master's recording: named blocks of C values, appended per sample, kept on disk once they grow large.

A block's names are its columns and its byte layout, so the two cannot disagree. A normal run (up to about
500 000 samples) is held in memory. Beyond ``SPILL_BYTES`` the blocks are appended to files in a private temporary
folder as the run goes on, so that a long run (``--force`` past the scenario's limits) does not grow the process;
:meth:`Recorder.columns` then maps those files (the folder is removed at once: the mappings keep the data until
they are dropped).
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
from ctypes import c_double
from pathlib import Path

import numpy as np

SPILL_BYTES = 64 * 2**20  # in memory up to this many bytes of recording, then on disk
CHECK_EVERY = 4096  # samples between two looks at the size (the master's hot loop calls maybe_spill)


class Recorder:
    """The recorded samples as named blocks; every sample appends one value array to each block."""

    def __init__(self, spill_bytes: int | None = None) -> None:
        self._blocks: list[tuple[list[str], type, bytearray]] = []
        self._spill_bytes = SPILL_BYTES if spill_bytes is None else spill_bytes
        self._folder: Path | None = None
        self._cleanup: weakref.finalize | None = None

    def block(self, names: list[str], ctype: type) -> bytearray:
        """A new block of columns ``names`` holding ``ctype`` values (c_double or c_int); append to it.

        Parameters
        ----------
        names : list of str
            Its columns, in the order of a sample's values.
        ctype : type
            c_double or c_int (any other is read as c_int).

        Returns
        -------
        bytearray
            The block: ``+=`` one sample's ctypes array of len(names) values.
        """
        buf = bytearray()
        self._blocks.append((list(names), ctype, buf))
        return buf

    @property
    def on_disk(self) -> bool:
        """Whether part of the recording has been written to disk.

        Returns
        -------
        bool
        """
        return self._folder is not None

    def maybe_spill(self) -> None:
        """Append the blocks to their files and empty them, once they hold more than the spill size."""
        if sum(len(buf) for _, _, buf in self._blocks) > self._spill_bytes:
            self._spill()

    def _spill(self) -> None:
        if self._folder is None:
            self._folder = Path(tempfile.mkdtemp(prefix="nmtf-recording-"))
            self._cleanup = weakref.finalize(self, shutil.rmtree, self._folder, True)  # also if the run fails
        for i, (_, _, buf) in enumerate(self._blocks):
            with open(self._folder / f"block{i}", "ab") as f:
                f.write(buf)
            del buf[:]  # in place: the master appends to this very bytearray

    def columns(self) -> dict[str, np.ndarray]:
        """Every column as float64, in block order, over the samples every block has (on disk: mapped, not
        read).

        Returns
        -------
        dict of str to np.ndarray
            Name -> one float64 value per sample (the fewest samples any block has).
        """
        if self._folder is not None:
            self._spill()
        arrays = []
        for i, (names, ctype, buf) in enumerate(self._blocks):
            dtype = np.float64 if ctype is c_double else np.intc
            if self._folder is None:
                flat = np.frombuffer(bytes(buf), dtype=dtype)
            else:
                path = self._folder / f"block{i}"
                flat = np.memmap(path, dtype=dtype, mode="r") if path.stat().st_size else np.empty(0, dtype)
            arrays.append((names, flat.reshape(-1, len(names))))
        rows = min((a.shape[0] for _, a in arrays), default=0)
        out = {name: (a[:rows, i] if a.dtype == np.float64 and self._folder is not None
                      else a[:rows, i].astype(np.float64)) for names, a in arrays for i, name in enumerate(names)}
        if self._cleanup is not None:
            self._cleanup()  # the files are unlinked; their mappings stay valid while the columns live
        return out
