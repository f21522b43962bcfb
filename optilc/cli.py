"""Command line: ``optilc design SPEC.yaml`` and ``optilc validate SPEC.yaml``.

Exit codes (DESIGN.md): 0 success; 2 a bad spec or a refused output directory (one paragraph,
no traceback); 1 a design that cannot be made (infeasible, solver or simulation failure).
The CLI only calls public functions, in the order of the data flow in DESIGN.md.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

from optilc._version import __version__
from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError

__all__ = ["main"]

EXIT_OK, EXIT_DESIGN_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="optilc", description="Design iterative learning control laws from a YAML spec: a "
        "learning law, its convergence certificate, a verification by simulated trials, and an "
        "HTML report with a summary.json twin.")
    parser.add_argument("--version", action="version", version=f"optilc {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    design = commands.add_parser("design", help="design, verify and write report.html + summary.json")
    design.add_argument("spec", metavar="SPEC.yaml", help="design spec (see docs/spec.md)")
    design.add_argument("--out", metavar="DIR", help="output directory (default reports/<spec name>/)")
    design.add_argument("--force", action="store_true", help="replace an existing report in DIR")
    design.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    validate = commands.add_parser("validate", help="check a spec without designing")
    validate.add_argument("spec", metavar="SPEC.yaml")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # --help, --version and usage errors: return argparse's code
        return int(exit_.code or 0)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    try:
        if args.command == "validate":
            return _validate(args)
        return _design(args)
    except (SpecError, DimensionError) as error:
        _say(f"optilc: error: {error}")
        return EXIT_BAD_INPUT
    except (InfeasibleDesign, SolverFailure) as error:
        _say(f"optilc: the design cannot be made: {error}")
        return EXIT_DESIGN_FAILED


def _say(message: str) -> None:
    print(message, file=sys.stderr)


def _validate(args) -> int:
    from optilc import design, spec

    loaded = spec.load(args.spec)
    if loaded.plant.kind == "planar_manipulator":
        return _validate_robot(args, loaded)
    built = design.build(loaded)
    names = [built.law.name]
    for index, learning in enumerate(loaded.compare or ()):
        law, _ = design.law_of(learning, spec=loaded, loop=built.loop, plant_set=built.plant_set, t=built.t,
                               reference=built.reference, variables=dict(loaded.task.variables),
                               disturbances=built.disturbances, path=f"compare[{index}]")
        names.append(law.name)
    _say(f"optilc: {args.spec} is a valid spec ({loaded.name}: {', '.join(names)} learning, "
         f"{loaded.task.samples} samples, {loaded.verify.trials} trials)")
    return EXIT_OK


def _design(args) -> int:
    from optilc import analysis, design, report, simulation, spec, studies

    started = time.perf_counter()
    progress = (lambda message: None) if args.quiet else (lambda message: _say(f"optilc: {message}"))
    loaded = spec.load(args.spec)
    out_dir = Path(args.out) if args.out else Path("reports") / loaded.name
    report.check_output(out_dir, force=args.force)
    if loaded.plant.kind == "planar_manipulator":
        return _design_robot(loaded, out_dir, args, progress, started)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        built = design.build(loaded)
    for warning in caught:
        progress(f"warning: {warning.message}")
    problem = simulation.LearningProblem(loop=built.loop, samples=loaded.task.samples, reference=built.reference,
                                  disturbances=built.disturbances)
    if built.synthesis is not None:
        progress(f"synthesis: {_synthesis_line(built.synthesis)}")
    certificate = analysis.certify(built.law, problem, plant_set=built.plant_set)
    progress(f"certificate: spectral radius {certificate.spectral_radius:.4g}, max singular value "
             f"{certificate.max_singular_value:.4g}")
    iteration = certificate.parameter_iteration
    if iteration is not None and iteration.basis_rank < iteration.basis_columns:
        progress(f"warning: the basis Psi is rank-deficient (rank {iteration.basis_rank} of "
                 f"{iteration.basis_columns} columns); theta is not unique")
    if not certificate.convergence.asymptotic:
        progress("warning: the certificate does not prove convergence; the trials show what happens")
    runs = []
    loops = [("design model", None)] + ([("actual plant", built.actual_loop)] if built.actual_loop else [])
    for label, actual in loops:
        history = simulation.run(built.loop, built.law, reference=built.reference, trials=built.trials,
                          actual=actual, disturbances=built.disturbances,
                          progress=not args.quiet and built.trials > 50)
        assessment = studies.assess(history, built.law, problem)
        runs.append(report.model.Verification(label=label, history=history, assessment=assessment))
        progress(f"{label}: error 2-norm {history.error_norm[0]:.4g} -> {history.error_norm[-1]:.4g} "
                 f"over {built.trials} trials")
    studies = _generalisation(loaded, built, runs[0].history, progress)
    drawn = _drawn_plants(built, progress)
    noise = None
    sources = loaded.verify.noise
    if sources.runs > 0 and max(sources.output_std, sources.output_disturbance_std, sources.input_disturbance_std) > 0:
        from optilc.studies.monte_carlo import monte_carlo_study

        noise = monte_carlo_study(built, runs=sources.runs)
        progress(f"noise: {noise.runs} Monte Carlo runs, last-trial measured RMS {noise.measured_rms_mean[-1]:.4g} "
                 f"against the predicted stationary {noise.predicted_rms:.4g}")
    delays = None
    if loaded.verify.delay_study is not None:
        from optilc.studies.delay import delay_study_of_design

        delays = delay_study_of_design(built)
        progress("delay study: " + "; ".join(
            f"d = {c.delay}: rho < 1 for eta in "
            + ("none" if c.eta_range_asymptotic.empty else f"({c.eta_range_asymptotic.low:.4g}, "
               f"{c.eta_range_asymptotic.high:.4g})") for c in delays.cases))
    identified = None
    if loaded.verify.identification is not None:
        from optilc.studies.identification import identification_study

        identified = identification_study(built)
        progress(f"identification: estimated delay {identified.estimate.delay} (true {identified.true_delay}), "
                 f"{identified.coverage:.0%} of the true Markov parameters inside their intervals")
    bounds = _gain_bounds(built, runs[0].history, progress)
    along = _trajectory_iterations(built, problem, runs[0].history, progress)
    schemes = None
    if loaded.compare:
        from optilc.studies.comparison import compare_laws

        schemes = compare_laws(built, primary_certificate=certificate, primary_history=runs[0].history,
                               progress=progress)
    model = report.build(built, certificate, runs, generalisation=studies, drawn=drawn, noise=noise,
                         delay_study=delays, identification=identified, schemes=schemes, gain_bounds=bounds,
                         trajectory_iterations=along)
    written = report.write(model, out_dir, force=args.force)
    progress(f"wrote {', '.join(str(p) for p in written)} in {time.perf_counter() - started:.2f} s")
    return EXIT_OK


def _validate_robot(args, loaded) -> int:
    from optilc.design import robot

    built = robot.build(loaded)
    laws = ", ".join(law.name for law in built.laws)
    _say(f"optilc: {args.spec} is a valid spec ({loaded.name}: {built.plant.n}-link arm, {laws} learning, "
         f"{built.trajectory.samples} samples, {loaded.verify.trials} trials)")
    return EXIT_OK


def _design_robot(loaded, out_dir, args, progress, started) -> int:
    """The robot pipeline (plant.kind: planar_manipulator): robot.build -> verify -> compare report."""
    from optilc import report
    from optilc.design import robot
    from optilc.report import compare
    from optilc.studies.robot import verify

    built = robot.build(loaded)
    progress(f"{built.plant.n}-link arm, {built.trajectory.samples} samples, laws {', '.join(l.name for l in built.laws)}")
    study = verify(built, progress=progress)
    if not study.step_check.passed:
        progress(f"warning: halving the integration step changes q by {study.step_check.max_change:.3g} rad "
                 f"(> {study.step_check.tolerance:g}); raise task.substeps")
    written = report.write(compare.build(study), out_dir, force=args.force)
    progress(f"wrote {', '.join(str(p) for p in written)} in {time.perf_counter() - started:.2f} s")
    return EXIT_OK


def _synthesis_line(result) -> str:
    solver = getattr(result, "solver", None)
    parts = [type(result).__name__]
    for name in ("rate", "bound"):
        if hasattr(result, name):
            parts.append(f"{name} {getattr(result, name):.4g}")
    if solver:
        parts.append(f"{solver} {getattr(result, 'status', '')} in {getattr(result, 'solve_time', float('nan')):.2f} s")
    return ", ".join(parts)


def _gain_bounds(built, history, progress):
    """[SA] 5.4.2 gain bounds along the design-model trials of a non-linear loop (None for LTI loops)."""
    if not built.loop.nonlinear:
        return None
    from optilc.analysis.nonlinear_gains import gain_bounds

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        bounds = gain_bounds(built.loop, history, reference=built.reference,
                             output_disturbance=built.disturbances.output,
                             input_disturbance=built.disturbances.input)
    for warning in caught:
        progress(f"warning: {warning.message}")
    if bounds.g_low is not None:
        progress(f"gain bounds: g(t) in [{bounds.g_low:.4g}, {bounds.g_high:.4g}] along {bounds.trials} trials"
                 + ("" if bounds.eta_range.empty else f": P-type admissible for 0 < eta < {bounds.eta_range.high:.4g}"))
    return bounds


def _trajectory_iterations(built, problem, history, progress):
    """A linear law's iteration linearised along the design-model trials of a non-linear loop."""
    if not built.loop.nonlinear or getattr(built.law, "nonlinear", False) or built.law.name == "parameterised":
        return None
    from optilc.analysis.along_trials import trajectory_iterations

    along = trajectory_iterations(built.law, problem, history)
    if along is not None:
        progress(f"along the trials: spectral radius {along.spectral_radius.min():.4g} .. "
                 f"{along.spectral_radius.max():.4g}, max singular value {along.max_singular_value.min():.4g} .. "
                 f"{along.max_singular_value.max():.4g} (trial Jacobians at trials "
                 f"{', '.join(map(str, along.trials))})")
    return along


def _drawn_plants(built, progress) -> tuple:
    """Histories of the trials on the plants drawn from the uncertainty set (seeded)."""
    from optilc import simulation

    if built.plant_set is None or not built.plant_set.drawn:
        return ()
    histories = tuple(simulation.run(built.loop, built.law, reference=built.reference, trials=built.trials,
                              actual=loop, disturbances=built.disturbances) for loop in built.plant_set.drawn)
    finals = [h.error_norm[-1] for h in histories]
    progress(f"{len(histories)} plants drawn from the set: final error 2-norm from {min(finals):.4g} to "
             f"{max(finals):.4g}")
    return histories


def _generalisation(loaded, built, history, progress) -> tuple:
    """The learned parameters applied to the tasks of verify.generalisation (parameterised laws)."""
    study = loaded.verify.generalisation
    if study is None:
        return ()
    from optilc.studies import generalisation

    results = generalisation(loaded, history.params[-1]["theta"], scales=study.scales or (),
                            variables=study.variables)
    for result in results:
        progress(f"generalisation, {result.label}: error 2-norm {result.error_norm:.4g} "
                 f"(without feed-forward {result.baseline_error_norm:.4g})")
    return results


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
