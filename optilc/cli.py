"""Command line: ``optilc design | validate | schema`` and, on a machine, ``learn | status | report | export``.

Exit codes (DESIGN.md): 0 success; 2 a bad spec or a refused output directory (one paragraph,
no traceback); 1 a design that cannot be made (infeasible, solver or simulation failure);
3 with ``--strict`` when the design review's verdict is ``reject`` (report written);
130 / 143 when Ctrl-C / SIGTERM ends the run (one line; a previous report stays as it was).
The CLI only calls public functions, in the order of the data flow in DESIGN.md.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
import warnings
from pathlib import Path

from optilc._version import __version__
from optilc.errors import DimensionError, InfeasibleDesign, SolverFailure, SpecError

__all__ = ["console", "main"]

EXIT_OK, EXIT_DESIGN_FAILED, EXIT_BAD_INPUT = 0, 1, 2
#: ``--strict``: the design was made but its review's verdict is ``reject``.
EXIT_REJECTED = 3
#: Ctrl-C and SIGTERM: 128 + the signal number, as shells report them.
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143


HELP_EPILOG = """examples:
  optilc validate designs/example_5_1.yaml           check a spec without designing
  optilc design designs/example_5_1.yaml             design, verify, write reports/example-5-1/
  optilc design spec.yaml --out DIR --force          replace the report in DIR
  optilc design spec.yaml --strict                   exit 3 when the review rejects the design
  optilc schema > optilc-spec.schema.json            the spec's JSON Schema, for editors
  optilc learn DIR/law --trial T.csv --out NEXT.csv  one learning step on a real machine
  optilc status DIR/law                              the learning curve of the measured trials
  optilc report DIR/law                              the report of the measured trials
  optilc export DIR/law --c OUT/                     C code of the law's update
  optilc identify TRIAL.csv --out plant.yaml         a design model from one recorded trial

exit codes:
  0    success (the verdict line says accept, warn or reject)
  1    the design cannot be made (infeasible, solver failure, non-finite simulation)
  2    bad input: a bad spec, a refused output directory, a usage error, a trial file
       that does not fit the law (or a duplicate / out-of-order trial: nothing written)
  3    --strict only: the design review's verdict is reject (the report is written)
  130  interrupted by Ctrl-C (a previous report stays as it was)
  143  terminated by SIGTERM (a previous report stays as it was)

docs: docs/cli.md (commands), docs/spec.md (the spec), docs/review.md (the design review),
      docs/machine.md (learning on a real machine), docs/c_export.md (the C update)"""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="optilc", description="Design iterative learning control laws from a YAML spec: a "
        "learning law, its convergence certificate, a verification by simulated trials, a design "
        "review, and an HTML report with a summary.json twin.", epilog=HELP_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"optilc {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    design = commands.add_parser("design", help="design, verify and write report.html + summary.json")
    design.add_argument("spec", metavar="SPEC.yaml", help="design spec (see docs/spec.md)")
    design.add_argument("--out", metavar="DIR", help="output directory (default reports/<spec name>/)")
    design.add_argument("--force", action="store_true", help="replace an existing report in DIR")
    design.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    design.add_argument("--strict", action="store_true",
                        help="exit 3 when the design review's verdict is reject (the report is still written)")
    validate = commands.add_parser("validate", help="check a spec without designing")
    validate.add_argument("spec", metavar="SPEC.yaml")
    commands.add_parser("schema", help="print the JSON Schema of the spec (for editors) on stdout")
    learn = commands.add_parser("learn", help="one run-to-run step on a real machine: a measured trial in, "
                                "the next feed-forward out (docs/machine.md)")
    learn.add_argument("law_dir", metavar="LAW_DIR", help="the law artifact optilc design wrote (DIR/law)")
    learn.add_argument("--trial", metavar="TRIAL.csv", required=True,
                       help="the measured trial: columns t, y (or y1, y2, ...), u_ff (or u_ff1, ...), optionally u_fb")
    learn.add_argument("--out", metavar="NEXT.csv", help="where to write the next input (default LAW_DIR/next_u_ff.csv)")
    learn.add_argument("--force", action="store_true", help="replace --out even if it is not the last issued input")
    status = commands.add_parser("status", help="the learning curve of the trials recorded in LAW_DIR")
    status.add_argument("law_dir", metavar="LAW_DIR")
    measured = commands.add_parser("report", help="report.html + summary.json of the trials recorded in LAW_DIR")
    measured.add_argument("law_dir", metavar="LAW_DIR")
    measured.add_argument("--out", metavar="DIR", help="output directory (default LAW_DIR/report/)")
    measured.add_argument("--force", action="store_true", help="replace an existing report in DIR")
    identify = commands.add_parser("identify", help="delay and Markov parameters from one recorded trial: a "
                                   "plant section {kind: markov} for a spec")
    identify.add_argument("trial", metavar="TRIAL.csv", help="t, y (or y1, ...), and u (plant input) or u_ff")
    identify.add_argument("--parameters", metavar="K", type=int, default=None,
                          help="number of Markov parameters (default min(N / (4 inputs), 200))")
    identify.add_argument("--out", metavar="PLANT.yaml", help="write the plant section here (default: stdout)")
    identify.add_argument("--csv", metavar="MARKOV.csv", help="also write the parameters as a CSV file beside "
                          "--out, which the section then names (for MIMO or long models)")
    identify.add_argument("--force", action="store_true", help="replace existing --out / --csv files")
    export = commands.add_parser("export", help="C code of the law's update step (CasADi's code generator)")
    export.add_argument("law_dir", metavar="LAW_DIR")
    export.add_argument("--c", metavar="OUT", required=True, dest="c_dir", help="folder for the .c and .h files")
    export.add_argument("--name", default="optilc_update", help="C function name (default optilc_update)")
    export.add_argument("--force", action="store_true", help="replace existing NAME.c / NAME.h in OUT")
    for command in (design, validate):
        command.add_argument("--allow-dir", metavar="DIR", action="append", default=[],
                             help="a folder besides the spec's own that its CSV files may come from (repeatable)")
        command.add_argument("--max-memory", metavar="GIB", type=_positive, default=None,
                             help="memory a design may plan to use (default: half of the available memory)")
        command.add_argument("--max-time", metavar="MINUTES", type=_positive, default=None,
                             help="estimated time a design may take (default: 5 minutes)")
    return parser


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def _budget(args):
    from optilc.design.limits import Budget

    return Budget.of(max_memory_gib=args.max_memory, max_minutes=args.max_time)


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
    previous = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread (an embedding program): SIGTERM keeps its handler
        previous = None
    try:
        with warnings.catch_warnings():
            _route_warnings(quiet=getattr(args, "quiet", False))
            return _run(args)
    except KeyboardInterrupt:
        _say("optilc: interrupted (Ctrl-C); no new report was written (a previous one is unchanged)")
        return EXIT_INTERRUPTED
    except Terminated:
        _say("optilc: terminated (SIGTERM); no new report was written (a previous one is unchanged)")
        return EXIT_TERMINATED
    except (SpecError, DimensionError) as error:
        _say(f"optilc: error: {error}")
        return EXIT_BAD_INPUT
    except (InfeasibleDesign, SolverFailure) as error:
        _say(f"optilc: the design cannot be made: {error}")
        return EXIT_DESIGN_FAILED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _run(args) -> int:
    """Dispatch to the command."""
    if args.command == "validate":
        return _validate(args)
    if args.command == "schema":
        return _schema()
    if args.command in _MACHINE_COMMANDS:
        try:
            return _MACHINE_COMMANDS[args.command](args)
        except OSError as error:  # a folder not writable, a file vanished: one line, like a bad input
            raise SpecError(f"{error.filename or 'a file'}: {error.strerror or error}") from None
    return _design(args)


def _learn(args) -> int:
    from optilc import machine

    outcome = machine.learn_step(args.law_dir, args.trial, out=args.out, force=args.force)
    _say(f"optilc: {outcome.summary()}")
    return EXIT_OK


def _status(args) -> int:
    from optilc import machine

    print(machine.status_text(args.law_dir))
    return EXIT_OK


def _export(args) -> int:
    from optilc import machine

    existing = [Path(args.c_dir) / f"{args.name}{suffix}" for suffix in (".c", ".h")]
    if any(path.exists() for path in existing) and not args.force:
        raise SpecError(f"{args.c_dir} already holds {args.name}.c / {args.name}.h; not overwritten (use --force)",
                        path="--c")
    exported = machine.export_law_c(args.law_dir, args.c_dir, name=args.name)
    _say(f"optilc: wrote {exported.source} and {exported.header}: the {exported.law} update of "
         f"{exported.samples} samples (delay {exported.delay}) as {exported.function}() (docs/c_export.md)")
    return EXIT_OK


def _measured_report(args) -> int:
    from optilc import machine

    written = machine.write_measured_report(args.law_dir, out=args.out, force=args.force)
    _say(f"optilc: wrote {', '.join(str(p) for p in written)} (the trials measured on the machine)")
    return EXIT_OK


def _identify(args) -> int:
    from optilc.machine.identify import identify
    from optilc.machine.trial_files import write_text_atomic

    identified = identify(args.trial, parameters=args.parameters)
    if args.out is None:
        if args.csv:
            raise SpecError("--csv writes the parameters beside the plant section: give --out PLANT.yaml too",
                            path="--csv")
        print(identified.yaml_text(), end="")
        _say(f"optilc: {identified.summary()}")
        return EXIT_OK
    out = Path(args.out)
    targets = [out] + ([out.parent / args.csv] if args.csv else [])
    for target in targets:
        if target.exists() and not args.force:
            raise SpecError(f"{target} exists; not overwritten (use --force)", path="--out")
    if args.csv:
        write_text_atomic(targets[1], identified.csv_text())
    write_text_atomic(out, identified.yaml_text(csv=args.csv))
    _say(f"optilc: {identified.summary()}; wrote {', '.join(str(t) for t in targets)} (use it as the spec's plant:)")
    return EXIT_OK


_MACHINE_COMMANDS = {"identify": _identify, "learn": _learn, "status": _status, "export": _export, "report": _measured_report}


def _route_warnings(*, quiet: bool) -> None:
    """Warnings become ``optilc: warning: ...`` lines (once each; none with --quiet).

    numpy's floating-point warnings ("invalid value encountered in ...") are not shown: the
    numerical guards turn non-finite results into errors, and the review judges the rest.
    """
    seen = set()

    def show(message, category, filename, lineno, file=None, line=None):
        text = str(message)
        if not quiet and text not in seen:
            seen.add(text)
            _say(f"optilc: warning: {text}")

    warnings.simplefilter("always")  # every warning reaches show(), which prints each text once
    warnings.filterwarnings("ignore", message=r".*encountered in", category=RuntimeWarning)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.showwarning = show


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like Ctrl-C, so the report writer restores the previous report."""


def _terminate(signum, frame):
    raise Terminated()


def _say(message: str) -> None:
    print(message, file=sys.stderr)


def _schema() -> int:
    """The spec's JSON Schema (pydantic's, draft 2020-12), without the fields the loader sets."""
    import json

    from optilc.spec.document import DesignSpec

    schema = DesignSpec.model_json_schema()
    for internal in ("source_path", "sha256", "source_text"):
        schema.get("properties", {}).pop(internal, None)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "optilc design spec"
    try:
        print(json.dumps(schema, indent=2, sort_keys=True))
        sys.stdout.flush()
    except BrokenPipeError:  # optilc schema | head: the reader has what it wanted
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return EXIT_OK


def _validate(args) -> int:
    from optilc import design, spec

    loaded = spec.load(args.spec)
    built = design.build(loaded, allow_dirs=args.allow_dir, budget=_budget(args))
    names = [built.law.name] + [law.name for _, _, law, _ in design.compared_laws(built)]
    plant = built.loop.plant
    what = f"{plant.arm.n}-link arm, " if hasattr(plant, "arm") else ""
    _say(f"optilc: {args.spec} is a valid spec ({loaded.name}: {what}{', '.join(names)} learning, "
         f"{built.samples} samples, {loaded.verify.trials} trials; designing takes {design.estimate(loaded).summary()})")
    return EXIT_OK


def _design(args) -> int:
    """One path for every plant: build -> certify -> run -> assess -> studies -> report (DESIGN.md)."""
    from optilc import analysis, design, machine, report, spec, studies

    started = time.perf_counter()
    progress = (lambda message: None) if args.quiet else _timed_progress()
    loaded = spec.load(args.spec)
    out_dir = Path(args.out) if args.out else Path("reports") / loaded.name
    report.check_output(out_dir, force=args.force)
    estimate = design.estimate(loaded)
    if estimate.seconds > 20:
        progress(f"estimate: {estimate.summary()} (--max-memory, --max-time: docs/spec.md, 'Size limits')")
    built = design.build(loaded, allow_dirs=args.allow_dir, budget=_budget(args))  # warnings: _route_warnings
    problem = built.problem()
    if built.synthesis is not None:
        progress(f"synthesis: {_synthesis_line(built.synthesis)}")
    certificate = analysis.certify(built.law, problem, plant_set=built.plant_set)
    _certificate_progress(certificate, progress)
    zeros = analysis.design_zeros(built.loop)
    _zeros_progress(zeros, built.law.name, progress)
    frequency = analysis.frequency_view(built.law, problem,
                                        plants=built.plant_set.drawn if built.plant_set is not None else (),
                                        covered=built.plant_set.covered if built.plant_set is not None else ())
    runs, seconds = [], []
    loops = [("design model", None)] + ([("actual plant", built.actual_loop)] if built.actual_loop else [])
    for label, actual in loops:
        run_started = time.perf_counter()
        # One line per trial when the run is long: many trials, or long trials (a robot's 16,001 samples).
        history = built.run(actual=actual, progress=not args.quiet and (built.trials > 50 or built.samples > 10_000))
        seconds.append(time.perf_counter() - run_started)
        assessment = studies.assess(history, built.law, problem)
        runs.append(report.model.Verification(label=label, history=history, assessment=assessment))
        progress(f"{label}: error 2-norm {history.error_norm[0]:.4g} -> {history.error_norm[-1]:.4g} "
                 f"over {built.trials} trials")
    generalised = _generalisation(loaded, built, runs[0].history, progress, allow_dirs=args.allow_dir)
    drawn = _drawn_plants(built, progress)
    noise = _noise_study(loaded, built, progress)
    delays = None
    if loaded.verify.delay_study is not None:
        delays = studies.delay_study_of_design(built)
        progress("delay study: " + "; ".join(
            f"d = {c.delay}: rho < 1 for eta in "
            + ("none" if c.eta_range_asymptotic.empty else f"({c.eta_range_asymptotic.low:.4g}, "
               f"{c.eta_range_asymptotic.high:.4g})") for c in delays.cases))
    identified = None
    if loaded.verify.identification is not None:
        identified = studies.identification_study(built)
        progress(f"identification: estimated delay {identified.estimate.delay} (true {identified.true_delay}), "
                 f"{identified.coverage:.0%} of the true Markov parameters inside their intervals")
    bounds = _gain_bounds(built, runs[0].history, progress)
    along = _trajectory_iterations(built, problem, runs[0].history, progress)
    schemes = None
    if loaded.compare:
        schemes = studies.compare_laws(built, primary_certificate=certificate, primary_history=runs[0].history,
                                       progress=progress)
    robot = _robot_study(built, runs, schemes, trial_seconds=seconds[0] / (built.trials + 1), progress=progress)
    review = studies.review_design(certificate, runs, drawn=drawn, zeros=zeros, actuator=built.loop.actuator,
                                   noisy=_noisy(problem))
    model = report.build(built, certificate, runs, generalisation=generalised, drawn=drawn, noise=noise,
                         delay_study=delays, identification=identified, schemes=schemes, gain_bounds=bounds,
                         trajectory_iterations=along, robot=robot, review=review, frequency=frequency)
    law_files = machine.law_files(built, runs[0].history)
    written = report.write(model, out_dir, force=args.force, extra=law_files)
    progress(f"wrote {', '.join(str(p) for p in written if p.parent == out_dir)} and the law artifact "
             f"{out_dir / 'law'}/ in {time.perf_counter() - started:.2f} s")
    _law_progress(law_files, out_dir, progress)
    _say(_verdict_line(review))
    if args.strict and review.verdict == "reject":
        return EXIT_REJECTED
    return EXIT_OK


def _law_progress(law_files: dict, out_dir: Path, progress) -> None:
    """Whether ``optilc learn`` can run the law from the artifact (and why not)."""
    import json

    learn = json.loads(law_files["law/law.json"])["learn"]
    if learn["supported"]:
        progress(f"on the machine: optilc learn {out_dir / 'law'} --trial TRIAL.csv --out NEXT.csv "
                 "(docs/machine.md)")
    else:
        progress(f"optilc learn cannot run this law: {learn['reason']}")


def _timed_progress():
    """A progress printer that adds the step's time, ``[2.31 s]``, when it took more than a second.

    A step is what ran since the previous line (building and synthesis, the certificate, each run,
    each study, writing the report).
    """
    last = [time.perf_counter()]

    def progress(message: str) -> None:
        now = time.perf_counter()
        took = now - last[0]
        last[0] = now
        _say(f"optilc: {message}" + (f" [{took:.2f} s]" if took > 1.0 else ""))

    return progress


def _verdict_line(review) -> str:
    """``optilc: verdict: reject (input_chatter: ...; feedback_growth: ...)``, printed even with --quiet."""
    deciding = "; ".join(f"{f.check} on the {f.model}: {f.message}" for f in review.deciding)
    return f"optilc: verdict: {review.verdict}" + (f" ({deciding})" if deciding else " (every check passed)")


def _noisy(problem) -> bool:
    """True when the trials carry measurement noise or disturbances that change from trial to trial."""
    return problem.disturbances is not None and problem.disturbances.varies_per_trial


def _zeros_progress(zeros, law: str, progress) -> None:
    """The zeros of the design map, before any trial runs (when one is near or outside the unit circle)."""
    from optilc.studies import Thresholds

    if zeros.computed and zeros.zeros.size and zeros.largest_magnitude >= Thresholds().near_unit_circle:
        listed = ", ".join(f"{z.real:.3g}" if abs(z.imag) < 1e-9 else f"{z.real:.3g}{z.imag:+.3g}j"
                           for z in zeros.zeros[:4])
        progress(f"zeros of the design map near or outside the unit circle: {listed} ({law} learning; see the review)")


def _certificate_progress(certificate, progress) -> None:
    convergence = certificate.convergence
    if convergence.domain == "energy":
        progress(f"certificate: {convergence.method} argument (no lifted model)"
                 if convergence.method != "none" else "certificate: none for this law")
        return
    if convergence.method == "monotone argument":
        progress("certificate: the error 2-norm never increases on the design model (steepest step; no iteration "
                 "matrix, the rate is what the trials show)")
        return
    nominal = certificate.nominal or convergence
    def radius(value: float) -> str:
        import math

        return f"{value:.4g}" if math.isfinite(value) else "not computed"

    line = (f"certificate: spectral radius {radius(nominal.spectral_radius)}, max singular value "
            f"{nominal.max_singular_value:.4g} on the design model")
    if certificate.per_plant:
        line += (f"; worst of the plant set ({certificate.plants} plants): {radius(certificate.spectral_radius)}, "
                 f"{certificate.max_singular_value:.4g}")
    progress(line)
    iteration = certificate.parameter_iteration
    if iteration is not None and iteration.basis_rank < iteration.basis_columns:
        progress(f"warning: the basis Psi is rank-deficient (rank {iteration.basis_rank} of "
                 f"{iteration.basis_columns} columns); theta is not unique")
    if not convergence.asymptotic:
        progress("warning: the certificate does not prove convergence; the trials show what happens")


def _noise_study(loaded, built, progress):
    """The Monte Carlo batch of verify.noise (runs > 0 and a noise source), or None."""
    sources = loaded.verify.noise
    if sources.runs == 0 or max(sources.output_std, sources.output_disturbance_std, sources.input_disturbance_std) == 0:
        return None
    from optilc.studies.monte_carlo import monte_carlo_study

    noise = monte_carlo_study(built, runs=sources.runs)
    progress(f"noise: {noise.runs} Monte Carlo runs, last-trial measured RMS {noise.measured_rms_mean[-1]:.4g} "
             f"against the predicted stationary {noise.predicted_rms:.4g}")
    return noise


def _robot_study(built, runs, schemes, *, trial_seconds: float, progress):
    """Trial energy of every robot law and the step-halving check of the primary law (None for other plants)."""
    if not hasattr(built.loop.plant, "arm"):
        return None
    from optilc.studies.robot import robot_study

    study = robot_study(built, runs[0].history, schemes, trial_seconds=trial_seconds)
    check = study.step_check
    progress(f"step halving: {check.substeps} -> {2 * check.substeps} RK4 sub-steps per sample changes q by "
             f"at most {check.max_change:.3g} rad ({'within' if check.passed else 'ABOVE'} {check.tolerance:g} rad)")
    if not check.passed:
        progress(f"warning: halving the integration step changes q by {check.max_change:.3g} rad "
                 f"(> {check.tolerance:g}); raise task.substeps")
    return study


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
    """[SA] 5.4.2 gain bounds along the design-model trials of a non-linear loop (None for LTI loops and arms)."""
    if not built.loop.nonlinear or getattr(built.law, "energy_certificate", False):
        return None
    from optilc.analysis.nonlinear_gains import gain_bounds

    bounds = gain_bounds(built.loop, history, reference=built.reference,
                         output_disturbance=built.disturbances.output, input_disturbance=built.disturbances.input)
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
    if built.plant_set is None or not built.plant_set.drawn:
        return ()
    histories = tuple(built.run(actual=loop) for loop in built.plant_set.drawn)
    finals = [h.error_norm[-1] for h in histories]
    progress(f"{len(histories)} plants drawn from the set: final error 2-norm from {min(finals):.4g} to "
             f"{max(finals):.4g}")
    return histories


def _generalisation(loaded, built, history, progress, *, allow_dirs=()) -> tuple:
    """The learned parameters applied to the tasks of verify.generalisation (parameterised laws)."""
    study = loaded.verify.generalisation
    if study is None:
        return ()
    from optilc.studies import generalisation

    results = generalisation(loaded, history.params[-1]["theta"], scales=study.scales or (),
                            variables=study.variables, allow_dirs=allow_dirs)
    for result in results:
        progress(f"generalisation, {result.label}: error 2-norm {result.error_norm:.4g} "
                 f"(without feed-forward {result.baseline_error_norm:.4g})")
    return results


def console() -> int:
    """The console script: :func:`main`, then Ctrl-C and SIGTERM quiet for the interpreter's shutdown.

    A signal that arrives after the command has finished (its output written, its exit code
    known) would otherwise interrupt Python's finalisation and print a traceback; with the
    default actions restored the process just ends, as a killed process does.
    """
    code = main()
    for number in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(number, signal.SIG_DFL)
        except ValueError:  # not the main thread
            pass
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console())
