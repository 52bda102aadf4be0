"""The FMI boundary of both FMUs' native loader, through their binary with ctypes, in a host process of its own:
resource locations in every form a host may pass (RFC 3986 file URIs, escaped or not, folders whose names need
escaping) and in forms it must not, NULL arguments, and instances freed twice or used after their free. Every
row must end with an instance that runs, or with NULL and one logged error naming the cause; never a crash."""

from __future__ import annotations

import ctypes
import json
import subprocess
import sys
from pathlib import Path

import pytest

OK = "instance"
BOUNDARY = [  # (FMU, resource location: {res} is the resources folder, {uri} its fmpy URI; what must happen)
    *[(key, form, OK) for key in ("plant", "controller")
      for form in ("file://{res}", "file:{res}", "file://localhost{res}", "{res}", "{uri}", "file://{res}/",
                   "odd:ü dir", "odd:a#b", "odd:c%d", "odd:e?f")],
    ("plant", "", "is not a file: URI"), ("controller", "http://example.com{res}", "is not a file: URI"),
    ("plant", "file:///no/such/folder", "is not this FMU's resources folder"),
    ("controller", "file://otherhost{res}", "names the host \"otherhost\""),
    ("plant", "file://{res}%G1", "malformed escape"), ("controller", "file:relative/resources", "no absolute path"),
    ("plant", "file://{res}%00", "escaped NUL"), ("controller", "odd:g%20h", "which pythonfmu reads as a space"),
    ("plant", "NULL", "fmuResourceLocation is NULL"), ("controller", "NULL name", "instanceName is NULL"),
    ("plant", "free twice", OK), ("controller", "free twice", OK),
]


def _id(row: tuple) -> str:
    return f"{row[0]}:{row[1] or 'empty'}"


def boundary_host(fmus: dict[str, str], workdir: str) -> None:
    """Run every BOUNDARY row in this process and print one JSON line each (the test runs it in a subprocess)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    from fmpy.logging import addLoggerProxy

    messages: list[tuple[int, str]] = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda _e, _n, st, _c, text: messages.append((st, text.decode())))
    callbacks.allocateMemory, callbacks.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
    addLoggerProxy(ctypes.byref(callbacks))
    unzipped: dict[tuple[str, str], Path] = {}

    def unzip(key: str, folder: str) -> Path:
        if (key, folder) not in unzipped:
            unzipped[key, folder] = Path(extract(fmus[key], unzipdir=f"{workdir}/{key}/{folder}"))
        return unzipped[key, folder]

    def binary(d: Path):
        md = read_model_description(str(d))
        lib = ctypes.CDLL(str(d / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"))
        lib.fmi2Instantiate.restype = ctypes.c_void_p
        lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                                        ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
        for name in ("fmi2FreeInstance", "fmi2Terminate", "fmi2EnterInitializationMode"):
            getattr(lib, name).argtypes = [ctypes.c_void_p]
        lib.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                            ctypes.c_int, ctypes.c_double]
        return lib, md.guid.encode()

    for key, form, _ in BOUNDARY:
        d = unzip(key, form[4:] if form.startswith("odd:") else "plain")
        res = d / "resources"
        location = res.as_uri() if form.startswith("odd:") else form.format(res=res, uri=res.as_uri())
        lib, guid = binary(d)
        messages.clear()
        name = None if form == "NULL name" else b"boundary"
        where = None if form == "NULL" else (res.as_uri() if form in ("NULL name", "free twice") else location).encode()
        c = lib.fmi2Instantiate(name, 1, guid, where, ctypes.addressof(callbacks), 0, 0)
        result = {"id": _id((key, form)), "instance": bool(c), "errors": [m for s, m in messages if s >= 3]}
        if c:
            result["setup"] = lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0)
            result["init"] = lib.fmi2EnterInitializationMode(c)
            lib.fmi2FreeInstance(c)
            if form == "free twice":
                lib.fmi2FreeInstance(c)  # the second free: ignored
                result["after_free"] = lib.fmi2Terminate(c)  # a call into the freed instance: fmi2Error
        print(json.dumps(result), flush=True)
    print("host finished", flush=True)


@pytest.fixture(scope="module")
def boundary_results(plant_fmu: Path, controller_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    work = tmp_path_factory.mktemp("boundary_host")
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import test_boundary as t; "
            "t.boundary_host({'plant': sys.argv[2], 'controller': sys.argv[3]}, sys.argv[4])")
    done = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent), str(plant_fmu),
                           str(controller_fmu), str(work)], capture_output=True, text=True, timeout=300, check=False,
                          cwd=work)
    lines = done.stdout.strip().splitlines()
    return {"returncode": done.returncode, "stderr": done.stderr, "last": lines[-1] if lines else "",
            "rows": {r["id"]: r for r in map(json.loads, lines[:-1])}}


def test_the_host_survives_every_row(boundary_results: dict) -> None:
    assert boundary_results["returncode"] == 0, boundary_results["stderr"][-3000:]
    assert boundary_results["last"] == "host finished"
    assert set(boundary_results["rows"]) == {_id(r) for r in BOUNDARY}


@pytest.mark.parametrize("row", BOUNDARY, ids=_id)
def test_a_resource_location_is_read_or_refused_naming_the_cause(boundary_results: dict, row: tuple) -> None:
    _, form, expected = row
    r = boundary_results["rows"][_id(row)]
    if expected == OK:
        assert r["instance"] and r["errors"] == [] and r["setup"] == 0 and r["init"] == 0, r
        if form == "free twice":
            assert r["after_free"] == 3, r  # fmi2Error, not a crash
    else:
        assert not r["instance"], r
        assert len(r["errors"]) == 1 and "fmi2Instantiate refused" in r["errors"][0], r
        assert expected in r["errors"][0], r
