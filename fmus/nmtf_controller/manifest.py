"""A compiled problem's manifest, ``<library>.sha256`` beside it: the library's size and SHA-256, recorded when it
is compiled and checked before it is loaded or shipped (:func:`verified`), and the CasADi version that generated
its code (:func:`built_with`, which the library's users name in what they log and in why they refuse it).

It knows nothing of the problem: ``nmtf_controller.library`` writes it (:func:`write_manifest`) and reads it to
find a library, ``nmtf_controller.plan``'s solver to say where a library it cannot load came from.
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def manifest_of(library: Path) -> Path:
    """Where a compiled library's size and digest are kept: beside it.

    Parameters
    ----------
    library : Path
        The compiled library.

    Returns
    -------
    Path
        ``<library>.sha256``.
    """
    return library.with_name(library.name + ".sha256")


def _fingerprint(path: Path) -> str:
    data = path.read_bytes()
    return f"{hashlib.sha256(data).hexdigest()} {len(data)}"


def verified(library: Path) -> bool:
    """The library is whole: its size and SHA-256 are those recorded when it was compiled (the manifest's first
    line). A truncated or overwritten library must never be loaded (dlopen of a truncated one dies of SIGBUS) nor
    shipped.

    Parameters
    ----------
    library : Path
        The compiled library.

    Returns
    -------
    bool
        False also where the library or its manifest cannot be read.
    """
    try:
        lines = manifest_of(library).read_text(encoding="utf-8").splitlines()
        return bool(lines) and lines[0].strip() == _fingerprint(library)
    except OSError:
        return False


def built_with(library: Path) -> str | None:
    """The CasADi version that generated the library's code, as its manifest records it.

    Parameters
    ----------
    library : Path
        The compiled library.

    Returns
    -------
    str or None
        For example ``"3.8.2"``; None where the manifest names none (written before it did) or cannot be read.
    """
    try:
        lines = manifest_of(library).read_text(encoding="utf-8").splitlines()
    except OSError:
        return None
    return next((line.split()[1] for line in lines[1:] if line.startswith("casadi ") and len(line.split()) == 2),
                None)


def write_manifest(library: Path, casadi_version: str | None = None) -> Path:
    """Record the library's size and SHA-256 beside it (:func:`manifest_of`) and, where given, the CasADi version
    that generated its code.

    Parameters
    ----------
    library : Path
        The compiled library, as it is to be verified (:func:`verified`).
    casadi_version : str or None
        For example ``"3.8.2"``; None records none (as manifests did before they recorded it).

    Returns
    -------
    Path
        The manifest.
    """
    manifest = manifest_of(library)
    manifest.write_text(f"{_fingerprint(library)}\n" + (f"casadi {casadi_version}\n" if casadi_version else ""),
                        encoding="utf-8")
    return manifest
