"""What our FMU archives say about themselves, made honest after pythonfmu has built them.

pythonfmu 0.7 ships ``binaries/win64`` and ``binaries/darwin64`` (its own libraries, without our native loader,
never tested here: advertised, they promise platforms that do not work), gives the model description a UUID1 GUID
(the build host's MAC address and clock), names itself the generation tool and writes no copyright. Here:

- only ``binaries/linux64`` is kept, the platform CI tests;
- the GUID is a UUID made from a SHA-256 of what defines the model: every member outside ``binaries/`` (the Python
  sources and data in ``resources/``, the documentation) and the model description without its GUID and
  generation time. The same FMU built twice has the same GUID, a changed one another; the binaries (pythonfmu's,
  fixed by its version, which the generation tool names, and our loader, which is compiled with the GUID) are
  left out;
- ``generationTool`` names this project and pythonfmu, and ``copyright`` and ``license`` are set.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import re
import uuid
import zipfile
from pathlib import Path

from .native_loader import PLATFORM

COPYRIGHT = "Copyright (c) 2026 the puma-nmtf authors"
LICENSE = "MIT"
_ROOT = re.compile(r"<fmiModelDescription\b[^>]*>", re.S)
_ATTRIBUTE = r'\s{name}="[^"]*"'


def shipped(name: str) -> bool:
    """A member the finished FMU keeps: everything but the binaries of untested platforms."""
    return not name.startswith("binaries/") or name.startswith(f"binaries/{PLATFORM}/")


def _set(tag: str, name: str, value: str) -> str:
    """The root tag with attribute ``name`` set to ``value`` (added after the FMI version where missing)."""
    pattern = re.compile(_ATTRIBUTE.format(name=name))
    if pattern.search(tag):
        return pattern.sub(lambda _m: f' {name}="{value}"', tag, count=1)
    return tag.replace("<fmiModelDescription", f'<fmiModelDescription {name}="{value}"', 1)


def content_guid(members: dict[str, bytes]) -> str:
    """The GUID of an FMU with these members: a UUID from a SHA-256 of the content, in FMI's braces."""
    h = hashlib.sha256()
    for name in sorted(members):
        if name.startswith("binaries/"):
            continue
        data = members[name]
        if name == "modelDescription.xml":
            text = data.decode("utf-8")
            tag = _ROOT.search(text)
            if tag:
                bare = re.sub(_ATTRIBUTE.format(name="(guid|generationDateAndTime)"), "", tag.group(0))
                text = text[:tag.start()] + bare + text[tag.end():]
            data = text.encode("utf-8")
        h.update(name.encode("utf-8") + b"\0" + len(data).to_bytes(8, "little") + data)
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=5)) + "}"


def finished_description(text: str, guid: str) -> str:
    """The model description with our GUID, generation tool, copyright and license."""
    tag = _ROOT.search(text)
    if tag is None:
        raise ValueError("the model description has no fmiModelDescription element")
    new = tag.group(0)
    tool = f"puma-nmtf {importlib.metadata.version('puma-nmtf')} (PythonFMU {importlib.metadata.version('pythonfmu')})"
    for name, value in (("guid", guid), ("generationTool", tool), ("copyright", COPYRIGHT), ("license", LICENSE)):
        new = _set(new, name, value)
    return text[:tag.start()] + new + text[tag.end():]


def finish(fmu: Path) -> str:
    """Rewrite ``fmu`` in place as the module docstring says; returns its GUID."""
    with zipfile.ZipFile(fmu) as zf:
        infos = [info for info in zf.infolist() if shipped(info.filename)]
        members = {info.filename: zf.read(info) for info in infos}
    described = finished_description(members["modelDescription.xml"].decode("utf-8"), "")
    members["modelDescription.xml"] = described.encode("utf-8")
    guid = content_guid(members)  # of the finished description (the GUID itself left out)
    members["modelDescription.xml"] = finished_description(described, guid).encode("utf-8")
    rebuilt = fmu.with_name(fmu.name + ".finishing")
    with zipfile.ZipFile(rebuilt, "w", zipfile.ZIP_DEFLATED) as out:
        for info in infos:
            out.writestr(info, members[info.filename], compress_type=zipfile.ZIP_DEFLATED)
    rebuilt.replace(fmu)
    return guid
