"""The FMI boundary of both FMUs' native loader, through their binary with ctypes, in a host process of its own:
resource locations in every form a host may pass (RFC 3986 file URIs, escaped or not, folders whose names need
escaping) and in forms it must not, NULL arguments, instances freed twice or used after their free, and FMU
states freed twice, used after their free, outliving their instance or not the FMU's. Every row must end with an
instance that runs, or with NULL (fmi2Error for a state) and one logged error naming the cause; never a crash."""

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
STATES = [  # (FMU, misuse of an FMU state: what each call must return, 0 fmi2OK or 3 fmi2Error)
    ("plant", "state freed twice"), ("controller", "state freed twice"),
    ("plant", "state set after its free"), ("controller", "state serialized after its free"),
    ("plant", "state outlives its instance"), ("controller", "state outlives its instance"),
    ("plant", "state not the FMU's"), ("controller", "state of the other FMU"),
]
STATE_ERROR = "the FMU state is not one this FMU handed out, or it was freed already"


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
    for key, form in STATES:
        result = {"id": _id((key, form)), **state_misuse(lambda k: (*binary(unzip(k, "plain")),
                                                                    unzip(k, "plain") / "resources"),
                                                         key, form, callbacks, messages)}
        print(json.dumps(result), flush=True)
    print("host finished", flush=True)


def state_misuse(open_fmu, key: str, form: str, callbacks, messages: list) -> dict:
    """One STATES row: the statuses of the calls that misuse a state, in order, and the errors logged."""
    state_t = ctypes.c_void_p

    def instance(k: str):
        lib, guid, res = open_fmu(k)
        for name in ("fmi2GetFMUstate", "fmi2FreeFMUstate"):
            getattr(lib, name).argtypes = [ctypes.c_void_p, ctypes.POINTER(state_t)]
        lib.fmi2SetFMUstate.argtypes = [ctypes.c_void_p, state_t]
        lib.fmi2SerializedFMUstateSize.argtypes = [ctypes.c_void_p, state_t, ctypes.POINTER(ctypes.c_size_t)]
        c = lib.fmi2Instantiate(b"states", 1, guid, res.as_uri().encode(), ctypes.addressof(callbacks), 0, 0)
        lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0)
        lib.fmi2EnterInitializationMode(c)
        return lib, c

    lib, c = instance(key)
    s = state_t()
    got = lib.fmi2GetFMUstate(c, ctypes.byref(s))
    stale = s.value
    messages.clear()
    calls: list[int] = []
    if form == "state freed twice":
        calls += [lib.fmi2FreeFMUstate(c, ctypes.byref(s)), int(s.value is None),  # freed, and the pointer NULL
                  lib.fmi2FreeFMUstate(c, ctypes.byref(s)),  # the same (NULL) pointer again: nothing to do, OK
                  lib.fmi2FreeFMUstate(c, ctypes.byref(state_t(stale)))]  # a stale copy: refused
    elif form == "state set after its free":
        calls += [lib.fmi2FreeFMUstate(c, ctypes.byref(s)), lib.fmi2SetFMUstate(c, state_t(stale))]
    elif form == "state serialized after its free":
        size = ctypes.c_size_t()
        calls += [lib.fmi2FreeFMUstate(c, ctypes.byref(s)),
                  lib.fmi2SerializedFMUstateSize(c, state_t(stale), ctypes.byref(size))]
    elif form == "state outlives its instance":  # another instance of the FMU may set it, and free it
        lib.fmi2FreeInstance(c)
        lib, c = instance(key)
        calls += [lib.fmi2SetFMUstate(c, s), lib.fmi2FreeFMUstate(c, ctypes.byref(s))]
    elif form == "state not the FMU's":
        junk = ctypes.create_string_buffer(64)
        calls += [lib.fmi2SetFMUstate(c, state_t(ctypes.addressof(junk))), lib.fmi2FreeFMUstate(c, ctypes.byref(s))]
    else:  # a state of the other FMU (each FMU's loader knows its own states)
        other, oc = instance("plant" if key == "controller" else "controller")
        o = state_t()
        other.fmi2GetFMUstate(oc, ctypes.byref(o))
        calls += [lib.fmi2SetFMUstate(c, o), other.fmi2FreeFMUstate(oc, ctypes.byref(o))]
        other.fmi2FreeInstance(oc)
    lib.fmi2FreeInstance(c)
    return {"got": got, "calls": calls, "errors": [m for st, m in messages if st >= 3]}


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
    assert set(boundary_results["rows"]) == {_id(r) for r in BOUNDARY + STATES}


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


STATE_CALLS = {  # the statuses of each STATES row's calls (0 fmi2OK, 1 "the pointer is NULL now", 3 fmi2Error)
    "state freed twice": [0, 1, 0, 3], "state set after its free": [0, 3], "state serialized after its free": [0, 3],
    "state outlives its instance": [0, 0], "state not the FMU's": [3, 0], "state of the other FMU": [3, 0],
}


@pytest.mark.parametrize("row", STATES, ids=_id)
def test_a_state_misused_is_refused_naming_the_cause(boundary_results: dict, row: tuple) -> None:
    r = boundary_results["rows"][_id(row)]
    assert r["got"] == 0 and r["calls"] == STATE_CALLS[row[1]], r
    refused = STATE_CALLS[row[1]].count(3)
    assert len(r["errors"]) == refused and all(STATE_ERROR in e for e in r["errors"]), r
