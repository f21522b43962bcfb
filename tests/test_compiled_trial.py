"""Trial functions compiled to native code (optilc.models.compiled): equal to the VM, cached, safe.

The reference is CasADi's own virtual machine on the same Function: native code must give the
same numbers (bit for bit here: -O1 keeps IEEE arithmetic in CasADi's order; the tolerance is
1e-12). Every test compiles into its own ``tmp_path`` cache and starts with an empty in-process
memo, so what it sees is the disk.
"""

from __future__ import annotations

import json
import os
import warnings

import casadi as ca
import numpy as np
import pytest

from optilc.models import compiled
from optilc.models.compiled import NATIVE_MIN_WORK, cache_dir, native_function, trial_work
from optilc.models.manipulator import ManipulatorPlant, PlanarManipulator, StribeckFriction
from optilc.models.pd_feedback import PdFeedback
from optilc.models.trajectories import minimum_jerk
from optilc.simulation.loop import TwoDofLoop

_real_compile = compiled._compile

pytestmark = pytest.mark.skipif(compiled.shutil.which(compiled.COMPILER) is None, reason="no C compiler")


@pytest.fixture(autouse=True)
def fresh(monkeypatch, tmp_path):
    """An empty memo, a tmp cache (through the environment, as a user sets it) and the compiler on."""
    monkeypatch.setattr(compiled, "_loaded", {})
    monkeypatch.setenv("OPTILC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("OPTILC_NATIVE", raising=False)
    monkeypatch.delenv("CC", raising=False)
    return tmp_path / "cache"


def _step():
    """A small non-linear sample step (pendulum with friction, RK4 at 1 ms) and its trial over 400 samples."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")

    def f(s):
        return ca.vertcat(s[1], -9.81 * ca.sin(s[0]) - 0.4 * ca.tanh(s[1] / 0.05) + u)

    h = 1e-3
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("pendulum_step", [x, u], [x_next, ca.exp(x[0]) * x[1]])


def _trial(samples: int = 400):
    return _step().mapaccum("pendulum_trial", samples)


def _inputs(samples: int = 400):
    t = np.arange(samples) * 1e-3
    return np.array([0.3, 0.0]), np.sin(7 * t)[None, :]


def _values(function):
    x0, u = _inputs()
    return [np.asarray(item) for item in function(x0, u)]


def test_native_trial_equals_the_vm_trial(fresh):
    vm = _trial()
    native, how = native_function(vm, work=None)
    assert how.native and how.origin == "compiled" and how.compiler == "cc -O1"
    assert isinstance(native, ca.Function) and native.name() == vm.name()
    for a, b in zip(_values(native), _values(vm), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        assert np.array_equal(a, b)  # bit-identical on this machine (gcc -O1, no fast-math)
    assert how.text == "native code (CasADi C code generation, cc -O1, cached on disk)"
    assert how.path.startswith(str(fresh)) and how.path.endswith(".so")


def test_second_call_loads_the_cache_without_compiling(fresh, monkeypatch):
    first, how = native_function(_trial(), work=None)
    assert how.origin == "compiled"
    files = sorted(p.name for p in fresh.iterdir())
    assert len(files) == 2 and {name.rsplit(".", 1)[1] for name in files} == {"so", "json"}  # library + record

    def no_compile(*_args, **_kwargs):
        raise AssertionError("compiled a second time")

    monkeypatch.setattr(compiled, "_compile", no_compile)
    monkeypatch.setattr(compiled, "_loaded", {})  # a second process: only the disk remembers
    again, how = native_function(_trial(), work=None)
    assert how.native and how.origin == "cache"
    assert sorted(p.name for p in fresh.iterdir()) == files
    for a, b in zip(_values(first), _values(again), strict=True):
        assert np.array_equal(a, b)
    # Another expression is another key: a different trial length compiles its own library.
    monkeypatch.setattr(compiled, "_compile", _real_compile)
    _, other = native_function(_trial(401), work=None)
    assert other.origin == "compiled" and len(list(fresh.glob("*.so"))) == 2


@pytest.mark.parametrize("damage", ["library", "record", "half_written_record"])
def test_a_corrupt_cache_entry_is_not_loaded_but_compiled_again(fresh, monkeypatch, damage):
    _, how = native_function(_trial(), work=None)
    library = fresh / how.path.rsplit("/", 1)[-1]
    record = next(fresh.glob("*.json"))
    if damage == "library":
        # A half-written library (a new file: the loaded one is mapped, and overwriting it in place
        # would pull the code from under this process, which the cache itself never does).
        half = fresh / "half"
        half.write_bytes(library.read_bytes()[:library.stat().st_size // 2])
        os.replace(half, library)
    elif damage == "record":
        record.write_text(json.dumps({"library": library.name, "sha256": "0" * 64, "function": "x"}))
    else:
        record.write_text(record.read_text()[:20])
    monkeypatch.setattr(compiled, "_loaded", {})
    calls = []

    def counting(*args, **kwargs):
        calls.append(args)
        return _real_compile(*args, **kwargs)

    monkeypatch.setattr(compiled, "_compile", counting)
    native, how = native_function(_trial(), work=None)
    assert how.origin == "compiled" and len(calls) == 1
    for a, b in zip(_values(native), _values(_trial()), strict=True):
        assert np.array_equal(a, b)
    assert json.loads(record.read_text())["sha256"] == compiled._digest(fresh / how.path.rsplit("/", 1)[-1])


def test_no_compiler_falls_back_to_the_vm_with_a_notice(monkeypatch):
    monkeypatch.setattr(compiled, "COMPILER", "optilc-no-such-compiler")
    vm = _trial()
    with pytest.warns(RuntimeWarning, match=r"virtual machine .*no C compiler: 'optilc-no-such-compiler' is not on PATH"):
        function, how = native_function(vm, work=None)
    assert function is vm and not how.native and how.origin == "virtual machine"
    assert how.text.startswith("CasADi virtual machine (no C compiler")
    # PATH without any compiler gives the same, and the values are the VM's own.
    monkeypatch.setattr(compiled, "COMPILER", "cc")
    monkeypatch.setenv("PATH", "/nonexistent-optilc")
    with pytest.warns(RuntimeWarning, match=r"no C compiler: 'cc'"):
        function, how = native_function(vm, work=None)
    assert function is vm
    for a, b in zip(_values(function), _values(_trial()), strict=True):
        assert np.array_equal(a, b)


def test_a_failing_compiler_falls_back_to_the_vm(fresh, monkeypatch, tmp_path):
    broken = tmp_path / "broken-cc"
    broken.write_text("#!/bin/sh\necho 'broken-cc: internal error' >&2\nexit 4\n")
    broken.chmod(0o755)
    monkeypatch.setenv("CC", str(broken))
    vm = _trial()
    with pytest.warns(RuntimeWarning, match=r"C compiler .*broken-cc failed \(exit 4\): broken-cc: internal error"):
        function, how = native_function(vm, work=None)
    assert function is vm and not how.native
    assert not list(fresh.glob("*.so")) and not list(fresh.glob("*.json"))  # nothing half-made left behind
    assert not [p for p in fresh.iterdir() if p.is_dir()]


def test_turned_off_and_short_trials_stay_on_the_vm_silently(monkeypatch):
    vm = _trial()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        function, how = native_function(vm, work=NATIVE_MIN_WORK - 1)
        assert function is vm and "short trial" in how.reason
        monkeypatch.setenv("OPTILC_NATIVE", "0")
        function, how = native_function(vm, work=None)
        assert function is vm and how.reason == "native code turned off by OPTILC_NATIVE=0"


def test_a_function_casadi_cannot_generate_stays_on_the_vm():
    x = ca.MX.sym("x")
    integrator = ca.integrator("flow", "cvodes", {"x": x, "ode": -x}, 0.0, 0.1)
    with pytest.warns(RuntimeWarning, match="CasADi cannot generate C code for flow: Code generation not supported for Cvodes"):
        function, how = native_function(integrator, work=None)
    assert function is integrator and not how.native


def test_cache_directory_comes_from_the_environment(monkeypatch, tmp_path):
    assert cache_dir() == tmp_path / "cache"
    monkeypatch.delenv("OPTILC_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "optilc"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "optilc"


def _arm_loop(samples: int):
    arm = PlanarManipulator(masses=[5.0, 3.0, 1.0], lengths=[0.35, 0.30, 0.20], rotor_inertia=[0.8, 0.4, 0.1],
                            friction=[StribeckFriction(fbrk=4.0, fc=3.0, f=2.0, vst=0.1, vcoul=0.05)] * 3)
    motion = minimum_jerk(np.array([[0.0, 0.0, 0.0], [0.3, -0.6, 0.3]]), [samples * 1e-3 - 2e-3], [1e-3, 1e-3],
                          dt=1e-3, path="task")
    plant = ManipulatorPlant(arm=arm, dt=1e-3, initial_state=np.r_[motion.q[0], motion.qd[0]])
    return TwoDofLoop(plant=plant, feedback=PdFeedback(L=[30, 15, 4], a=10.0, dt=1e-3, channels=3)), motion


def test_the_loop_compiles_a_long_trial_and_keeps_a_short_one_on_the_vm(monkeypatch):
    # The shipped arm's 16,001 samples are 6.4e7 instruction-samples; a short trial and a lower
    # threshold keep this test fast.
    monkeypatch.setattr(compiled, "NATIVE_MIN_WORK", 1_000_000)
    loop, motion = _arm_loop(700)
    samples = motion.samples
    step = loop._step_function()
    assert trial_work(step, samples) >= compiled.NATIVE_MIN_WORK  # ~3e3 instructions x 701 samples
    how = loop.trial_compilation(samples)
    assert how.native and loop.trial_function(samples) is loop.trial_function(samples)
    signals = {"reference_rate": motion.qd, "reference_acceleration": motion.qdd,
               "input_disturbance": 0.2 * np.sin(np.arange(samples) * 1e-3)[:, None] * np.ones(3)}
    native = loop.simulate(np.zeros((samples, 3)), motion.q, **signals)
    monkeypatch.setenv("OPTILC_NATIVE", "0")
    on_vm, _ = _arm_loop(700)
    assert not on_vm.trial_compilation(samples).native
    reference = on_vm.simulate(np.zeros((samples, 3)), motion.q, **signals)
    for name in ("y", "u_fb", "e_measured"):
        np.testing.assert_allclose(getattr(native, name), getattr(reference, name), rtol=0, atol=1e-12)
    monkeypatch.delenv("OPTILC_NATIVE")
    short, motion = _arm_loop(100)
    assert "short trial" in short.trial_compilation(motion.samples).reason


def test_an_ode_plant_trial_is_native_above_the_threshold_and_equal_to_the_vm(monkeypatch):
    from optilc.models.ode import OdePlant

    def pendulum():
        return OdePlant.from_expressions(states={"th": "w", "w": "-9.81*sin(th) - 0.3*w + u"}, inputs=["u"],
                                         outputs={"y": "th"}, initial_state={"th": 1.0, "w": 0.0}, dt=0.01,
                                         substeps=4)

    u = np.sin(np.arange(500) * 0.05)[:, None]
    on_vm = pendulum().simulate(u)  # 500 samples x ~100 instructions: below the threshold
    monkeypatch.setattr(compiled, "NATIVE_MIN_WORK", 1)
    plant = pendulum()
    native = plant.simulate(u)
    assert plant.trial_function(500).is_a("External")
    np.testing.assert_allclose(native, on_vm, rtol=0, atol=1e-12)


def test_call_samples_reads_and_writes_numpy_memory_and_equals_a_plain_call():
    from optilc.models.compiled import call_samples

    trial, (x0, u) = _trial(), _inputs()
    x_next, y = call_samples(trial, x0, u.T)  # u as (N, 1): one row per sample
    plain = _values(trial)
    assert x_next.shape == (400, 2) and y.shape == (400, 1)
    assert np.array_equal(x_next, plain[0].T) and np.array_equal(y, plain[1].T)
    # A sparse output falls back to the plain call, with the same layout.
    x = ca.SX.sym("x", 2)
    sparse = ca.Function("sparse", [x], [ca.diag(x)])
    (out,) = call_samples(sparse, np.array([1.0, 2.0]))
    np.testing.assert_array_equal(out, np.diag([1.0, 2.0]))
    with pytest.raises(ValueError, match=r"pendulum_trial: input 1 expects \(1, 400\) values, got shape \(399,\)"):
        call_samples(trial, x0, u[0, :399])
    with pytest.raises(ValueError, match="pendulum_trial: expected 2 inputs, got 1"):
        call_samples(trial, x0)


def test_a_cache_directory_that_cannot_be_made_or_written_falls_back_to_the_vm(monkeypatch, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    vm = _trial()
    with pytest.warns(RuntimeWarning, match=r"the cache directory .*a-file/cache cannot be made"):
        function, how = native_function(vm, work=None, cache=blocker / "cache")
    assert function is vm and not how.native

    def refused(*_args, **_kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(compiled.tempfile, "TemporaryDirectory", refused)
    with pytest.warns(RuntimeWarning, match=r"C code of pendulum_trial cannot be written .*: Permission denied"):
        function, how = native_function(vm, work=None)
    assert function is vm and not how.native
    monkeypatch.setattr(compiled, "_source", lambda function: "/* a new expression */")
    with pytest.warns(RuntimeWarning, match=r"the cache directory .* cannot be written: Permission denied"):
        function, how = native_function(vm, work=None)
    assert function is vm and how.reason.endswith("cannot be written: Permission denied")


def test_a_cache_others_could_write_is_never_loaded(fresh, monkeypatch):
    """A library is code: a world-writable cache folder falls back to the VM (nothing loaded from it), and a
    library swapped for a symbolic link (with a record rewritten to its checksum) is compiled again."""
    native_function(_trial(), work=None)
    fresh.chmod(0o777)
    monkeypatch.setattr(compiled, "_loaded", {})
    with pytest.warns(RuntimeWarning, match="is not private"):
        function, how = native_function(_trial(), work=None)
    assert not how.native and "not private" in how.reason
    fresh.chmod(0o700)
    library = next(fresh.glob("*.so"))
    planted = fresh.parent / "planted.so"
    library.rename(planted)
    library.symlink_to(planted)
    record = next(fresh.glob("*.json"))
    entry = json.loads(record.read_text())
    entry["sha256"] = compiled._digest(planted)
    record.write_text(json.dumps(entry))
    monkeypatch.setattr(compiled, "_loaded", {})
    _, how = native_function(_trial(), work=None)
    assert how.native and how.origin == "compiled"  # the link was not loaded
    assert not library.is_symlink()


def test_a_cached_library_that_does_not_load_is_compiled_again(fresh, monkeypatch):
    """A cached library whose bytes match its record but that does not load (another machine's build, say; the
    dynamic loader is made to refuse it here, as one process cannot load a path twice) is compiled again once, and
    the new one is loaded."""
    native_function(_trial(), work=None)
    monkeypatch.setattr(compiled, "_loaded", {})
    real_external, refused = ca.external, []

    def external(name, path):
        if not refused:
            refused.append(path)
            raise RuntimeError("cannot load shared library: wrong ELF class")
        return real_external(name, path)

    monkeypatch.setattr(ca, "external", external)
    function, how = native_function(_trial(), work=None)
    assert refused and how.native and how.origin == "compiled"
    for a, b in zip(_values(function), _values(_trial()), strict=True):
        assert np.array_equal(a, b)
