"""The compiled cycle's cache trusts nothing it finds: every library is verified before it
is opened (manifest: key, size, SHA-256; without one, opened and compared in a child
first), rebuilt or bypassed when it does not check out, and all of it before the machine
is activated."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime.control.pid import PIDController
from rppm_opt.runtime.cycle import codegen
from rppm_opt.runtime.loop import ControlLoop
from rppm_opt.runtime.machines.sim.machine import SimulatedMachine

pytestmark = pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")

#: A short compiled run in a child process (this process never opens a cached library, so a
#: library damaged on disk is met as a fresh process meets it); prints the summary's keys.
_CHILD = """
import json, sys, warnings
import rppm_opt as ro
from rppm_opt.runtime import simulate
from rppm_opt.runtime.control.pid import PIDController, PIDGains
from rppm_opt.runtime.cycle.codegen import CycleCacheWarning
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    run = simulate(ro.RPPM.preset("6bar"), PIDController(PIDGains(kp=float(sys.argv[1]))),
                   "hold", duration=0.02, cycle_backend="c")
s = run.summary
volts = run.log[[c for c in run.log.columns if c.startswith("v_")]].to_numpy()
print(json.dumps({
    "stop": s["stop_reason"], "cycle": s["cycle"], "notes": s.get("cycle_warnings", []),
    "warned": [str(w.message) for w in caught if issubclass(w.category, CycleCacheWarning)],
    "volts": volts.tolist(),
}))
"""


def _run(cache, kp=100.0, **env):
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(kp)], capture_output=True, text=True, timeout=300,
        env={**os.environ, "RPPM_OPT_CACHE": str(cache), **env},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["stop"] == "completed"
    return out


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A cache with the libraries of two gains (each built once by a run), and the
    commands of the first."""
    cache = tmp_path_factory.mktemp("cycles")
    reference = {}
    for kp in (100.0, 50.0):
        before = set(cache.glob("*/*.so"))
        reference[kp] = _run(cache, kp)["volts"]
        (lib,) = set(cache.glob("*/*.so")) - before
        (cache / f"{lib.stem}.kp").write_text(str(kp))  # which library is which gain's
    return cache, reference


def _found(folder):
    """The gains' libraries in a cache folder: gain -> (library, manifest)."""
    found = {}
    for note in folder.glob("*.kp"):
        kp = float(note.read_text())
        (lib,) = folder.glob(f"*/{note.stem}.so")
        found[kp] = (lib, lib.with_suffix(".json"))
    return found


def _garble(kind):
    def garble(found):
        lib, _ = found[100.0]
        data = lib.read_bytes()
        lib.write_bytes({"truncated": data[: len(data) // 3], "empty": b"",
                         "garbage": b"\x7fELF" * 99}[kind])  # fmt: skip
        return {}

    return garble


def _other_gains(with_manifest):
    def swap(found):
        (lib, manifest), (other, other_manifest) = found[100.0], found[50.0]
        shutil.copy(other, lib)
        if with_manifest:
            shutil.copy(other_manifest, manifest)
        else:
            manifest.unlink()
        return {}

    return swap


def _manifest_removed(found):
    lib, manifest = found[100.0]
    manifest.unlink()
    return {"stamp": lib.stat().st_mtime_ns}


def _emptied_without_compiler(found):
    found[100.0][0].write_bytes(b"")
    return {"env": {"CC": "no-such-compiler"}}


#: What each test does to its copy of the built cache before its run: scenario -> a function
#: of the copy's libraries that damages them and returns what the test needs to know.
SCENARIOS = {
    "sound": lambda found: {},
    **{kind: _garble(kind) for kind in ("truncated", "empty", "garbage")},
    "other gains, their manifest": _other_gains(True),
    "other gains, no manifest": _other_gains(False),
    "from before manifests": _manifest_removed,
    "no compiler": _emptied_without_compiler,
}


@dataclass
class Scenario:
    """One test's copy of the built cache, as damaged, and the run on it (or its error)."""

    folder: object
    found: dict
    reference: dict
    facts: dict
    run: dict | Exception | None = None

    def result(self) -> dict:
        if isinstance(self.run, Exception):
            raise self.run
        return self.run


@pytest.fixture(scope="module")
def scenarios(request, built, tmp_path_factory):
    """The selected tests' scenarios: each a copy of the built cache, damaged as the test
    says, and a compiled run on it in a child, two children at a time (each has its own
    cache folder): scenario -> :class:`Scenario`."""
    template, reference = built
    selected = [
        name
        for name in SCENARIOS
        if any(
            item.path == request.path and item.callspec.params.get("scenario") == name
            for item in request.session.items
            if hasattr(item, "callspec")
        )
    ]
    out = {}
    for name in selected:
        copy = tmp_path_factory.mktemp("cycles")
        shutil.copytree(template, copy, dirs_exist_ok=True)
        found = _found(copy)
        out[name] = Scenario(copy, found, reference, SCENARIOS[name](found))

    def run(case: Scenario):
        try:
            case.run = _run(case.folder, **case.facts.get("env", {}))
        except Exception as exc:  # the scenario's test raises it
            case.run = exc

    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(run, out.values()))
    return out


@pytest.mark.parametrize("scenario", ["sound"])
def test_a_built_library_has_a_manifest_that_vouches_for_it(scenarios, scenario):
    """The manifest beside a built library holds its key, size and SHA-256 (read back from
    the file itself), and the next run loads it without a warning."""
    case = scenarios[scenario]
    lib, manifest = case.found[100.0]
    info = json.loads(manifest.read_text())
    assert info["size"] == lib.stat().st_size
    assert info["sha256"] == hashlib.sha256(lib.read_bytes()).hexdigest()
    assert lib.parent.name.endswith(info["key"])
    again = case.result()
    assert again["cycle"] == "fused-c" and not again["warned"] and not again["notes"]
    assert again["volts"] == case.reference[100.0]


@pytest.mark.parametrize("scenario", ["truncated", "empty", "garbage"])
def test_a_damaged_library_is_rebuilt_not_opened(scenarios, scenario):
    """A truncated, empty or garbage library at the cache path is never opened (a truncated
    one kills the process that maps it): the run rebuilds it, says so in its summary and as
    a warning, and runs compiled with the same commands."""
    case = scenarios[scenario]
    lib, manifest = case.found[100.0]
    run = case.result()
    assert run["cycle"] == "fused-c" and run["volts"] == case.reference[100.0]
    (note,) = run["notes"]
    assert "rebuilding" in note and str(lib) in note
    assert run["warned"] == [note]
    assert (
        hashlib.sha256(lib.read_bytes()).hexdigest() == json.loads(manifest.read_text())["sha256"]
    )


@pytest.mark.parametrize("scenario", ["other gains, their manifest", "other gains, no manifest"])
def test_a_library_of_other_gains_under_this_key_is_refused(scenarios, scenario):
    """A library built for other gains, copied under this key (with its own manifest, or
    none), is refused: by the manifest's key, or by a child process that compares its
    answers with the in-process cycle's. The run rebuilds and gives the true commands."""
    case = scenarios[scenario]
    run = case.result()
    (note,) = run["notes"]
    with_manifest = scenario == "other gains, their manifest"
    assert ("manifest is for key" in note) if with_manifest else ("differs" in note)
    assert run["cycle"] == "fused-c" and run["volts"] == case.reference[100.0]


@pytest.mark.parametrize("scenario", ["from before manifests"])
def test_a_sound_library_from_before_manifests_is_kept(scenarios, scenario):
    """A library of this key without a manifest that answers as the in-process cycle does
    (checked in a child) is kept as it is: no rebuild, no warning, a manifest written."""
    case = scenarios[scenario]
    lib, manifest = case.found[100.0]
    run = case.result()
    assert run["cycle"] == "fused-c" and not run["warned"] and run["volts"] == case.reference[100.0]
    assert lib.stat().st_mtime_ns == case.facts["stamp"] and manifest.exists()


@pytest.mark.parametrize("scenario", ["no compiler"])
def test_without_a_compiler_a_bad_library_is_bypassed(scenarios, scenario):
    """No compiler to rebuild with: the damaged library is still not opened; the run
    evaluates in-process, says why, and gives the compiled cycle's commands to rounding."""
    case = scenarios[scenario]
    run = case.result()
    assert run["cycle"] == "fused-casadi"
    assert any("evaluating in-process" in n for n in run["notes"]) and run["warned"]
    np.testing.assert_allclose(run["volts"], case.reference[100.0], rtol=0, atol=1e-12)


class _Counting(SimulatedMachine):
    activations = 0

    def activate(self) -> None:
        type(self).activations += 1
        super().activate()


class _Unbuildable(PIDController):
    def configure(self, robot, period, motor) -> None:
        raise ro.errors.InvalidSettingError("this controller cannot be built")


def test_what_can_fail_is_prepared_before_the_amplifiers_come_on():
    """A controller that cannot be configured stops the run before the machine is
    activated: the amplifiers never came on, and the stop is named."""
    robot = ro.RPPM.preset("6bar")
    machine = _Counting(robot, start_pose(robot))
    loop = ControlLoop(
        robot, machine, _Unbuildable(), ro.runtime.Hold(start_pose(robot)), duration=0.01
    )
    run = loop.run()
    assert run.summary["stop_reason"] == "exception"
    assert "cannot be built" in run.summary["stop_detail"]
    assert _Counting.activations == 0 and not run.summary["amplifiers_enabled_at_end"]
