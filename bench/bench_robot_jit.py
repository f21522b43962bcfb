"""Benchmark (not a test): the robot trial as native code against the CasADi VM and a Python loop (issue 13, items 6 and 8).

Prints one table, every number measured in this run, for the arm of designs/robot_ailc_3dof.yaml
(3 links, Stribeck friction, 16 s at 1 ms = 16,001 samples, the proposed adaptive ILC's
in-trial dynamics in the loop step) and for the same arm without rotor inertia (stiff: the
sub-steps ``task.substeps: auto`` chooses, 4, checked here by
:func:`optilc.design.robot.choose_substeps`):

- *native*: the trial function compiled by :func:`optilc.models.compiled.native_function`
  (CasADi C code generation, ``cc -O1``), one call per trial;
- *VM*: the same ``mapaccum`` on CasADi's virtual machine, one call per trial;
- *loop*: a Python ``for`` over the 16,001 samples calling the one-sample loop step compiled the
  same way (native code) the plain way (numpy in, ``DM`` out), the state carried in numpy;
- *loop buf*: the same loop through the step's buffer interface (no conversions), the fastest
  Python loop found here.

Both trials are called as :meth:`~optilc.simulation.loop.TwoDofLoop.simulate` calls them
(:func:`optilc.models.compiled.call_samples`: numpy memory, no ``DM`` conversion). Columns: time
per trial of each (the fastest of ``--repeats``, of at most 3 on the VM; the loops run once), the
ratios VM / native, loop / native and loop buf / native, the compile time (generate + compile +
load, into an empty cache directory), the load time from that cache in a fresh memo (what a
second process pays), and the largest difference of the outputs against the VM (the check that
all four compute the same trial). The machine is shared: only ratios measured together mean
anything. No dense algebra runs here, so BLAS threads do not matter.

Targets (issue 13, item 6): the stiff trial under 100 ms, and at least 20x the Python loop.

Run: ``python bench/bench_robot_jit.py [--repeats 10]`` (the load average is printed first: on a
shared 2-core machine a trial takes 1-3x its unloaded time).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from optilc import design, spec
from optilc.design.robot import choose_substeps
from optilc.models import compiled
from optilc.models.manipulator import PlanarManipulator

DESIGN = Path(__file__).resolve().parents[1] / "designs" / "robot_ailc_3dof.yaml"


def _best(function, repeats: int) -> tuple[float, object]:
    best, value = float("inf"), None
    for _ in range(repeats):
        started = time.perf_counter()
        value = function()
        best = min(best, time.perf_counter() - started)
    return best, value


def _without_rotor(arm: PlanarManipulator) -> PlanarManipulator:
    return PlanarManipulator(masses=arm.masses, lengths=arm.lengths, com=arm.com, inertia=arm.inertia,
                             friction=arm.joint_friction, gravity=arm.gravity)


def _python_loop(step, z0: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The trial as a Python loop over samples, calling the compiled one-sample step the plain way."""
    z, out = z0, []
    for k in range(rows.shape[0]):
        z_next, y = step(z, rows[k])
        z = np.asarray(z_next).reshape(-1)
        out.append(np.asarray(y).reshape(-1))
    return np.array(out)


def _python_loop_buffer(step, z0: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The same loop through the step's buffer interface (no conversions: the fastest Python loop here)."""
    buffer, evaluate = step.buffer()
    z, z_next = z0.copy(), np.empty_like(z0)
    out = np.empty((rows.shape[0], step.size1_out(1)))
    for k in range(rows.shape[0]):
        buffer.set_arg(0, memoryview(z))
        buffer.set_arg(1, memoryview(rows[k]))
        buffer.set_res(0, memoryview(z_next))
        buffer.set_res(1, memoryview(out[k]))
        evaluate()
        z, z_next = z_next, z
    return out


def _row(label: str, built, loop, repeats: int, cache: Path) -> str:
    law, samples = built.law, built.samples
    in_trial = law.in_trial(built.problem(loop))
    z0 = loop.initial_state(in_trial, law.initial_theta(loop.plant.arm.n_theta))
    zeros = np.zeros((samples, loop.nu))
    rows = np.ascontiguousarray(np.hstack([zeros, built.reference, np.zeros((samples, loop.ny)),
                                           built.disturbances.input, np.zeros((samples, loop.ny)),
                                           built.reference_rate, built.reference_acceleration]))
    step = loop._step_function(in_trial)
    vm_trial = step.mapaccum("loop_trial", samples)

    compiled._loaded.clear()
    native_trial, first = compiled.native_function(vm_trial, work=None, cache=cache)
    compiled._loaded.clear()  # a second process: only the disk cache remembers
    _, again = compiled.native_function(vm_trial, work=None, cache=cache)
    if not (first.native and first.origin == "compiled" and again.origin == "cache"):
        raise SystemExit(f"{label}: expected a compile then a cache hit, got {first} and {again}")
    native_step, _ = compiled.native_function(step, work=None, cache=cache)

    # Both trials are called as TwoDofLoop.simulate calls them (numpy memory, no DM conversion).
    native_time, native_out = _best(lambda: compiled.call_samples(native_trial, z0, rows)[1], repeats)
    vm_time, vm_out = _best(lambda: compiled.call_samples(vm_trial, z0, rows)[1], max(1, min(repeats, 3)))
    loop_time, loop_out = _best(lambda: _python_loop(native_step, z0, rows), 1)
    buffer_time, buffer_out = _best(lambda: _python_loop_buffer(native_step, z0, rows), 1)
    diff = max(float(np.max(np.abs(out - vm_out))) for out in (native_out, loop_out, buffer_out))
    return (f"{label:<31} {loop.plant.substeps:>8} {native_time * 1e3:>11.1f} {vm_time * 1e3:>8.1f} "
            f"{loop_time * 1e3:>10.0f} {buffer_time * 1e3:>13.0f} {vm_time / native_time:>7.1f} "
            f"{loop_time / native_time:>8.1f} {buffer_time / native_time:>8.1f} "
            f"{first.seconds:>11.2f} {again.seconds * 1e3:>10.1f} {diff:>10.1e}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    built = design.build(spec.load(DESIGN))
    plant = built.loop.plant
    bare = built.loop.with_plant(plant.with_arm(_without_rotor(plant.arm)))
    substeps, change = choose_substeps(bare, built.law, trajectory=built.trajectory,
                                       input_disturbance=built.disturbances.input)
    stiff = bare.with_plant(bare.plant.with_substeps(substeps))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    print(f"{built.samples} samples per trial; without rotor inertia auto chose {substeps} RK4 sub-steps "
          f"(trial 0 changes q by {change:.2g} rad at {2 * substeps})")
    print(f"{'arm':<31} {'substeps':>8} {'native [ms]':>11} {'VM [ms]':>8} {'loop [ms]':>10} "
          f"{'loop buf [ms]':>13} {'VM:nat':>7} {'loop:nat':>8} {'buf:nat':>8} {'compile [s]':>11} "
          f"{'load [ms]':>10} {'max |diff|':>10}")
    with tempfile.TemporaryDirectory(prefix="optilc-bench-cache-") as cache:
        for label, loop in ((f"shipped (rotor {list(plant.arm.rotor_inertia)})", built.loop),
                            ("without rotor inertia (stiff)", stiff)):
            print(_row(label, built, loop, args.repeats, Path(cache)), flush=True)


if __name__ == "__main__":
    main()
