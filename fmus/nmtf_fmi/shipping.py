"""Is the code this FMU runs the code it ships?

Every FMU loaded into one process shares one interpreter and one ``sys.modules``: if two FMUs ship a
package of the same name, the first one imported serves both. :func:`shipped_code_problem` compares each
imported module with the copy under the FMU's ``resources/`` folder (location, then ``__version__``, then
content) and says what differs; the FMU refuses to initialize if anything does.
"""

from __future__ import annotations

import hashlib
import importlib
import re
import sys
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType

_HASHED_SUFFIXES = (".py", ".toml")
_VERSION = re.compile(r"""^__version__\s*=\s*["']([^"']+)["']""", re.MULTILINE)
# (module name, folder or file it was imported from) -> digest of those files, taken while they existed: an
# importer may delete its unpacked FMU (libcosim does, and so does a master extracting into a temporary
# folder) while the module stays imported, and a later instance must still be able to compare.
_IMPORTED_DIGESTS: dict[tuple[str, str], str] = {}


def shipped_code_problem(resources: str | Path | None, names: Iterable[str]) -> str | None:
    """None if every module in ``names`` was imported from, or is identical to, its copy in ``resources``.

    ``names`` are top-level packages (shipped as ``resources/<name>/``) or single-file modules (shipped as
    ``resources/<name>.py``, e.g. the FMU script itself). ``resources`` None (a class instantiated outside
    an FMU) skips the check.
    """
    if not resources:
        return None
    root = Path(resources)
    for name in names:
        problem = _module_problem(root, name)
        if problem is not None:
            return problem
    return None


def _module_problem(root: Path, name: str) -> str | None:
    module = sys.modules.get(name) or importlib.import_module(name)
    loaded = _module_path(module)
    shipped = root / name if hasattr(module, "__path__") else root / f"{name}.py"
    if not shipped.exists():
        return f"module {name!r} is not shipped in this FMU's resources ({shipped} is missing)"
    if loaded.resolve() == shipped.resolve():
        _imported_digest(name, loaded)
        return None
    theirs, ours = getattr(module, "__version__", None), _shipped_version(shipped)
    if theirs != ours:
        return (f"this process already imported {name} {theirs} from {loaded}, but this FMU ships {name} {ours}; "
                "FMUs that ship different versions of one package cannot run in one process")
    imported = _imported_digest(name, loaded)
    if imported is None:
        return (f"this process already imported {name} from {loaded}, which no longer exists and was never "
                "compared with this FMU's copy; FMUs that ship this module cannot be verified in this process")
    if imported != _digest(shipped):
        return (f"this process already imported {name} from {loaded}, which differs from the copy this FMU "
                f"ships (same version {ours}); rebuild the FMUs from one source tree")
    return None


def _module_path(module: ModuleType) -> Path:
    """The package folder of a package, else the module's file."""
    file = Path(module.__file__ or "")
    return file.parent if file.name == "__init__.py" else file


def _imported_digest(name: str, loaded: Path) -> str | None:
    """Digest of the files ``name`` was imported from: remembered from the first look, else None if gone."""
    key = (name, str(loaded))
    if key not in _IMPORTED_DIGESTS:
        if not loaded.exists():
            return None
        _IMPORTED_DIGESTS[key] = _digest(loaded)
    return _IMPORTED_DIGESTS[key]


def _shipped_version(shipped: Path) -> str | None:
    init = shipped / "__init__.py" if shipped.is_dir() else shipped
    match = _VERSION.search(init.read_text(encoding="utf-8"))
    return match.group(1) if match else None


def _digest(path: Path) -> str:
    """SHA-256 over the relative names and bytes of the source/data files of a package (or one file)."""
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(
        p for p in path.rglob("*") if p.suffix in _HASHED_SUFFIXES and "__pycache__" not in p.parts)
    for f in files:
        h.update(f.relative_to(path.parent if path.is_file() else path).as_posix().encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()
