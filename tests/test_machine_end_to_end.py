"""End to end against a machine optilc does not know (issue 12, item 6).

The machine is tests/machine_program.py: a separate program (numpy only, never optilc) with its
own plant -- the plant of designs/example_5_1.yaml with its gain x1.15 and its pole at -1 moved
to -0.85 -- the spec's feedback, reference and output disturbance, measurement noise of its own
seed, and its own clock. Every step here is a subprocess, as on a real test rig:

    optilc design designs/example_5_1.yaml --out DIR        (once)
    python tests/machine_program.py --input NEXT.csv --output TRIAL.csv --trial K --seed S
    optilc learn DIR/law --trial TRIAL.csv --out NEXT.csv   (one run-to-run step)
    optilc status DIR/law

Trial 0 plays zeros (a ``t,u_ff`` file of zeros written here, ``u0.csv``), as the design's
simulation did. What is checked:

1. the ten error 2-norms against the machine's own prediction: its closed loop lifted from its
   Markov parameters (scipy's ZOH, independent of the machine's modal simulation, which is
   itself checked against it) gives the noise-free error of every trial and the exact Gaussian
   law of the noise part, hence a band for each norm and for each ratio of successive norms;
   the ratios also against the machine's contraction factor, next to the design's certificate
   (recomputed from the design model); every NEXT.csv equals the law's update of its trial;
2. a duplicate trial and an out-of-order trial are refused (exit 2) with nothing written;
3. ``optilc learn`` killed with SIGKILL at chosen moments of a step (random delays, moments
   around the commit, and -- with strace -- exactly between the commit and the rename) leaves a
   sound log holding the trial completely or not at all and NEXT.csv old or complete; the next
   call resumes, and the session ends with the same bytes as the uninterrupted one;
4. ``optilc status`` lists the trials of the log.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import sqlite3
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import toeplitz

from tests import machine_program as machine
from tests.conftest import DESIGNS, zoh_markov

OPTILC = str(Path(sys.executable).parent / "optilc")  # the console script pip installed
MACHINE = Path(machine.__file__)
#: The machine's noise seed (any; the bands below are not tuned to it).
MACHINE_SEED = 1217
TRIALS = 10
N = machine.SAMPLES
#: Seeds of the Monte Carlo draws of the noise law and of the kill moments.
MONTE_CARLO_SEED, KILL_SEED = 5, 9
#: Two-sided probability outside a norm band, per trial (Monte Carlo quantiles, MONTE_CARLO_DRAWS draws).
BAND_PROBABILITY = 2e-4
MONTE_CARLO_DRAWS = 100_000
#: SQLite columns that must be equal between two sessions that saw the same trials.
SAME_COLUMNS = "trial, trial_sha256, samples, error_norm, error_rms, error_max, y, u_ff, u_fb, u_next, clipped, next_sha256"


# ---------------------------------------------------------------------------------------------
# Running the programs
# ---------------------------------------------------------------------------------------------

def _run(command: list[str], *, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


def _learn_command(law: Path, trial: Path, out: Path) -> list[str]:
    return [OPTILC, "learn", str(law), "--trial", str(trial), "--out", str(out)]


def _play(feed: Path, trial_file: Path, k: int) -> None:
    """The machine plays ``feed`` as trial ``k`` and writes ``trial_file``."""
    made = _run([sys.executable, str(MACHINE), "--input", str(feed), "--output", str(trial_file), "--trial", str(k),
                 "--seed", str(MACHINE_SEED)])
    assert made.returncode == 0, made.stderr


def _zero_input(path: Path) -> Path:
    """Trial 0's feed-forward: zeros on the machine's clock (t = k dt), repr floats."""
    path.write_text("t,u_ff\n" + "".join(f"{machine.DT * k!r},0.0\n" for k in range(N)))
    return path


def _columns(text: str) -> dict[str, np.ndarray]:
    """CSV text with a header as {column: (N,) floats}, parsed by float() (correctly rounded)."""
    lines = text.splitlines()
    header = lines[0].split(",")
    table = np.array([[float(cell) for cell in line.split(",")] for line in lines[1:]])
    return {name: table[:, j] for j, name in enumerate(header)}


# ---------------------------------------------------------------------------------------------
# The trial log, read with sqlite3 directly
# ---------------------------------------------------------------------------------------------

def _query(database: Path, sql: str) -> list[tuple]:
    assert database.exists(), database
    connection = sqlite3.connect(database)
    try:
        return connection.execute(sql).fetchall()
    finally:
        connection.close()


def _count(database: Path) -> int:
    """Trials recorded (0 when the log or its table does not exist yet; sqlite3 must not create it)."""
    if not database.exists():
        return 0
    tables = _query(database, "SELECT name FROM sqlite_master WHERE type = 'table' AND name = 'trials'")
    return int(_query(database, "SELECT COUNT(*) FROM trials")[0][0]) if tables else 0


def _integrity(database: Path) -> str:
    return "no log yet" if not database.exists() else _query(database, "PRAGMA integrity_check")[0][0]


def _rows(database: Path) -> list[tuple]:
    return _query(database, f"SELECT {SAME_COLUMNS} FROM trials ORDER BY trial") if database.exists() else []


# ---------------------------------------------------------------------------------------------
# The uninterrupted session (module fixture): design, then ten trials
# ---------------------------------------------------------------------------------------------

@dataclass
class Session:
    """One learning session: its folder, law artifact and files, the bytes of every NEXT.csv."""

    folder: Path
    law: Path
    next_file: Path
    zero_file: Path
    trial_files: list[Path] = field(default_factory=list)
    next_bytes: list[bytes] = field(default_factory=list)
    learn_seconds: list[float] = field(default_factory=list)
    design_out: Path | None = None
    pristine_law: Path | None = None

    @property
    def database(self) -> Path:
        return self.law / "trials.sqlite"


def _new_session(folder: Path, law_source: Path) -> Session:
    folder.mkdir(parents=True)
    shutil.copytree(law_source, folder / "law")
    return Session(folder=folder, law=folder / "law", next_file=folder / "next.csv",
                   zero_file=_zero_input(folder / "u0.csv"))


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Session:
    """example_5_1 designed by the real command, then ten trials: machine program, optilc learn."""
    root = tmp_path_factory.mktemp("machine")
    started = time.perf_counter()
    design_out = root / "design"
    made = _run([OPTILC, "design", str(DESIGNS / "example_5_1.yaml"), "--out", str(design_out), "--quiet"],
                timeout=300)
    assert made.returncode == 0, made.stderr
    print(f"\noptilc design: {time.perf_counter() - started:.1f} s")
    # A copy of the artifact before any trial, for the interrupted session of the kill test.
    pristine = root / "pristine_law"
    shutil.copytree(design_out / "law", pristine)
    run = _new_session(root / "uninterrupted", design_out / "law")
    run.design_out, run.pristine_law = design_out, pristine
    started = time.perf_counter()
    for k in range(TRIALS):
        trial_file = run.folder / f"trial_{k:02d}.csv"
        _play(run.zero_file if k == 0 else run.next_file, trial_file, k)
        begun = time.perf_counter()
        learned = _run(_learn_command(run.law, trial_file, run.next_file))
        run.learn_seconds.append(time.perf_counter() - begun)
        assert learned.returncode == 0, learned.stderr
        assert f"trial {k} recorded: error 2-norm" in learned.stderr + learned.stdout
        run.trial_files.append(trial_file)
        run.next_bytes.append(run.next_file.read_bytes())
    print(f"ten trials (machine + optilc learn): {time.perf_counter() - started:.1f} s; optilc learn "
          f"{min(run.learn_seconds):.2f}-{max(run.learn_seconds):.2f} s a call")
    return run


# ---------------------------------------------------------------------------------------------
# 1. The learning curve against the machine's own prediction
# ---------------------------------------------------------------------------------------------

def _closed_loop(plant_markov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lifted (N, N) sensitivity S = (I + G K)^-1 and u_ff -> y map T = S G of the loop with K(z) = 9.55 - 3.55/z.

    G and K are the lower-triangular Toeplitz matrices of their Markov parameters (zero initial
    state, as every trial of a repetitive machine starts from rest).
    """
    zeros = np.zeros(N)
    plant = toeplitz(plant_markov[:N], zeros)
    taps = np.zeros(N)
    taps[: len(machine.FEEDBACK_TAPS)] = machine.FEEDBACK_TAPS
    sensitivity = np.linalg.solve(np.eye(N) + plant @ toeplitz(taps, zeros), np.eye(N))
    return sensitivity, sensitivity @ plant


def _norm_band(mean: np.ndarray, covariance: np.ndarray, rng) -> tuple[float, float]:
    """Quantiles BAND_PROBABILITY/2 and 1 - BAND_PROBABILITY/2 of ||x||, x ~ N(mean, covariance).

    Exact law, sampled: in the eigenbasis of the covariance, ||x||^2 = sum_i (a_i + sqrt(s_i) z_i)^2
    with z_i independent standard normal, a = U' mean (Monte Carlo, MONTE_CARLO_DRAWS draws). About
    ten draws lie beyond each quantile, so its probability is known to some 30 %, its value better.
    """
    variances, basis = np.linalg.eigh(covariance)
    scales, centre = np.sqrt(np.clip(variances, 0.0, None)), basis.T @ mean
    norms = np.concatenate([np.linalg.norm(centre + scales * rng.standard_normal((MONTE_CARLO_DRAWS // 4, N)), axis=1)
                            for _ in range(4)])
    low, high = np.quantile(norms, [BAND_PROBABILITY / 2, 1 - BAND_PROBABILITY / 2])
    return float(low), float(high)


def test_the_error_norms_follow_the_machines_own_contraction_down_to_its_noise_floor(session):
    summary = json.loads((session.design_out / "summary.json").read_text())
    law = json.loads((session.law / "law.json").read_text())
    assert law["kind"] == "p_type" and law["delay"] == 1 and law["window"] == N - 1
    eta = law["parameters"]["eta"]
    t = machine.DT * np.arange(N)
    reference, disturbance = machine.reference(t), machine.output_disturbance(t)
    # The machine tracks the law's reference (optilc evaluated the spec's expression, square = sign(sin);
    # 1e-12: two evaluations of sin may differ in the last bits).
    with np.load(session.law / "law.npz") as arrays:
        law_reference = arrays["reference"][:, 0]
    np.testing.assert_allclose(law_reference, reference, rtol=0, atol=1e-12)

    # The design's certificate, recomputed from the design model (conftest.zoh_markov: scipy's
    # ZOH): SISO p_type with the true delay, rho = |1 - eta h_1| (every eigenvalue of I - eta H,
    # [SA] (5.19)), and the largest singular value of the 59-sample window's I - eta H.
    _, design_t = _closed_loop(zoh_markov([1.8], np.poly([-1.0, -2.0, -9.5]), machine.DT, N))
    certificate = summary["design"]["certificate"]
    np.testing.assert_allclose(abs(1 - eta * design_t[1, 0]), certificate["spectral_radius"], rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(np.eye(N - 1) - eta * design_t[1:, :-1], 2),
                               certificate["max_singular_value"], rtol=1e-9)

    # The machine's own loop, lifted from its Markov parameters (scipy's ZOH of G_m).
    sensitivity, lifted = _closed_loop(zoh_markov([machine.PLANT_GAIN], np.poly(machine.PLANT_POLES), machine.DT, N))
    # Identity: the machine program's modal simulation is that loop, e = S (r - v - n) - T u_ff.
    check = np.random.default_rng(3)
    u_probe, n_probe = check.standard_normal(N), 0.01 * check.standard_normal(N)
    np.testing.assert_allclose(reference - machine.run_trial(u_probe, noise=n_probe),
                               sensitivity @ (reference - disturbance - n_probe) - lifted @ u_probe, rtol=0, atol=1e-12)
    window = np.eye(N - 1) - eta * lifted[1:, :-1]
    machine_rho, machine_factor = abs(1 - eta * lifted[1, 0]), np.linalg.norm(window, 2)
    assert machine_rho < 1 and machine_factor < 1, "the design's eta must still contract on the machine"

    # Error of trial k: e_k = d_k + z_k. Noise-free part d_{k+1} = M d_k, M = I - eta T P (P: the
    # one-sample advance, the law's u_{k+1}(t) = u_k(t) + eta e_k(t + 1) on the window), d_0 = S (r - v).
    # Noise part z_k = -S n_k + sum_{j<k} M^(k-1-j) (I - M) S n_j, n_j ~ N(0, sigma^2 I) independent.
    advance = np.eye(N, k=1)
    iteration = np.eye(N) - eta * lifted @ advance
    sigma = machine.NOISE_STD
    noise_free, covariances = [sensitivity @ (reference - disturbance)], []
    learned_noise = []  # M^(k-1-j) (I - M) S, newest first
    for k in range(TRIALS):
        covariances.append(sigma ** 2 * (sensitivity @ sensitivity.T + sum(b @ b.T for b in learned_noise)))
        learned_noise = [(np.eye(N) - iteration) @ sensitivity] + [iteration @ b for b in learned_noise]
        noise_free.append(iteration @ noise_free[-1])
    rng = np.random.default_rng(MONTE_CARLO_SEED)
    bands = [_norm_band(noise_free[k], covariances[k], rng) for k in range(TRIALS)]
    predicted = [float(np.sqrt(noise_free[k] @ noise_free[k] + np.trace(covariances[k]))) for k in range(TRIALS)]

    # What the machine measured: the norms in the log are ||r - y|| of the trial files (r: the law's).
    norms = [row[0] for row in _query(session.database, "SELECT error_norm FROM trials ORDER BY trial")]
    assert len(norms) == TRIALS
    errors = [law_reference - _columns(path.read_text())["y"] for path in session.trial_files]
    np.testing.assert_allclose(norms, [np.linalg.norm(e) for e in errors], rtol=1e-12, atol=0)
    simulated = law["trials"]["error_norm"]
    print(f"\ncertificate (design model): spectral radius {certificate['spectral_radius']:.4f}, largest singular "
          f"value {certificate['max_singular_value']:.4f}; machine: rho = |1 - eta h_1| = {machine_rho:.4f}, "
          f"||I - eta H_m|| = {machine_factor:.4f}")
    print("trial  error 2-norm  ratio   predicted (band)                 noise-free  design simulation")
    for k in range(TRIALS):
        ratio = f"{norms[k] / norms[k - 1]:.3f}" if k else "     "
        print(f"{k:5d}  {norms[k]:12.6f}  {ratio}   {predicted[k]:.6f} ({bands[k][0]:.6f}..{bands[k][1]:.6f})  "
              f"{np.linalg.norm(noise_free[k]):10.6f}  {simulated[k]:.6f}")
    print("error norms:", [float(f"{x:.6g}") for x in norms])

    # Every norm in its band (two-sided probability BAND_PROBABILITY per trial for a random seed).
    for k in range(TRIALS):
        assert bands[k][0] <= norms[k] <= bands[k][1], (k, norms[k], bands[k])
    # Each ratio of successive norms in the band the two norm bands give, and below the machine's
    # contraction factor plus what the noise can add: ||e_{k+1}|| <= ||M e_k|| + ||S (n_k - n_{k+1})||,
    # with ||M e|| <= |e(0)| + ||I - eta H_m|| ||e|| (M leaves e(0) alone and maps e(1:) by the window's
    # I - eta H_m), |e_k(0)| observed, ||S (n_k - n_{k+1})|| below its 1 - BAND_PROBABILITY/2 quantile.
    _, noise_step = _norm_band(np.zeros(N), 2 * sigma ** 2 * sensitivity @ sensitivity.T, rng)
    for k in range(TRIALS - 1):
        ratio = norms[k + 1] / norms[k]
        assert bands[k + 1][0] / bands[k][1] <= ratio <= bands[k + 1][1] / bands[k][0], (k, ratio)
        assert ratio <= machine_factor + (abs(errors[k][0]) + noise_step) / norms[k], (k, ratio)
    # While the noise-free error dominates (the bands of successive trials do not overlap) the norm
    # goes down, by about the machine's factor: the design's promise of monotone decrease holds.
    separated = [k for k in range(TRIALS - 1) if bands[k + 1][1] < bands[k][0]]
    assert separated == list(range(len(separated))) and len(separated) >= 4, separated
    assert all(norms[k + 1] < norms[k] for k in separated)
    # The last trial is at the noise floor: its noise-free part is below a tenth of the noise's rms.
    noise_rms = float(np.sqrt(np.trace(covariances[-1])))
    assert np.linalg.norm(noise_free[TRIALS - 1]) < 0.1 * noise_rms
    print(f"noise floor (rms of the noise part at trial {TRIALS - 1}): {noise_rms:.6f}; last norm {norms[-1]:.6f}")

    # Every NEXT.csv is the law's update of its trial: u_{k+1} = u_k + eta [e_k(1:), 0] (p_type,
    # delay 1, window N - 1; 1e-12 of the input's peak: the sums may round differently).
    u = np.zeros(N)
    for k in range(TRIALS):
        u = u + eta * np.append(errors[k][1:], 0.0)
        columns = _columns(session.next_bytes[k].decode())
        np.testing.assert_array_equal(columns["t"], t)
        np.testing.assert_allclose(columns["u_ff"], u, rtol=0, atol=1e-12 * np.abs(u).max(), err_msg=f"trial {k}")


# ---------------------------------------------------------------------------------------------
# 2. Duplicate and out-of-order trials
# ---------------------------------------------------------------------------------------------

def _snapshot(run: Session) -> tuple:
    """What a refused step must leave alone: NEXT.csv's bytes, the log's rows, the files beside them."""
    listing = sorted(p.name for p in [*run.folder.iterdir(), *run.law.iterdir()]
                     if not p.name.endswith(("-wal", "-shm")))  # SQLite's own files come and go on close
    return run.next_file.read_bytes(), _rows(run.database), listing


def test_duplicate_and_out_of_order_trials_are_refused_with_nothing_written(session):
    copy = session.folder / "trial_04_again.csv"  # the same bytes under another name
    copy.write_bytes(session.trial_files[4].read_bytes())
    replayed = session.folder / "trial_10_replayed.csv"  # plays the input issued after trial 6
    old_next = session.folder / "next_after_6.csv"
    old_next.write_bytes(session.next_bytes[6])
    _play(old_next, replayed, TRIALS)
    cases = [(session.trial_files[-1], "this trial was recorded before, as trial 9"),
             (session.trial_files[4], "this trial was recorded before, as trial 4"),
             (copy, "this trial was recorded before, as trial 4"),
             (replayed, "out of order: this trial played the input issued after trial 6, but trial 9 has been "
                        "recorded since")]
    for trial_file, message in cases:
        before = _snapshot(session)
        refused = _run(_learn_command(session.law, trial_file, session.next_file))
        assert refused.returncode == 2, (trial_file.name, refused.stderr)
        assert message in refused.stderr and "Nothing was written" in refused.stderr, refused.stderr
        assert _snapshot(session) == before, trial_file.name
        assert _count(session.database) == TRIALS and _integrity(session.database) == "ok"
    assert session.next_file.read_bytes() == session.next_bytes[-1]


# ---------------------------------------------------------------------------------------------
# 3. kill -9 in the middle of a step
# ---------------------------------------------------------------------------------------------

def _kill_at_rename(command: list[str]) -> list[str]:
    """``command`` under strace, which delivers SIGKILL when the process enters rename(2) (any variant).

    Not with ``--seccomp-bpf``: strace 6.1 does not inject under it.
    """
    return ["strace", "-f", "-qq", "-o", os.devnull, "-e", "trace=rename,renameat,renameat2",
            "-e", "inject=rename,renameat,renameat2:signal=KILL", *command]


def _strace_kills_at_rename(folder: Path) -> bool:
    """True when strace is installed, may trace a child here and its injected SIGKILL stops a rename."""
    if shutil.which("strace") is None:
        return False
    source = folder / "probe"
    source.write_text("x")
    probe = _run(_kill_at_rename([sys.executable, "-c", "import os, sys; os.replace(sys.argv[1], sys.argv[2])",
                                  str(source), str(folder / "probe_moved")]), timeout=60)
    killed = probe.returncode == -9 and source.exists()
    source.unlink(missing_ok=True)
    return killed


def _kill_moment(k: int, seen: set, typical: float, rng, *, strace: bool) -> tuple[str, float]:
    """When to kill the step of trial k: (how, seconds).

    ``delay``: seconds after the start, uniform over 10-95 % of a typical call (start-up, the
    update, the commit, or the exit after it). ``staged``: seconds after the staged NEXT file
    appears beside NEXT.csv (it is written just before the log's insert and commit, so a few ms
    land around the commit). ``rename``: strace delivers SIGKILL when the process enters rename(2),
    the move of the staged file after the commit. Late in the session, a moment that has not been
    hit yet is aimed at.
    """
    late = k >= TRIALS - 3
    if late and "before commit" not in seen:
        return "delay", 0.3 * typical
    if late and strace and "after commit, before rename" not in seen:
        return "rename", 0.0
    if late and not seen & {"after commit, before rename", "after rename"}:
        return "staged", 0.05
    if k == 5 and strace:
        return "rename", 0.0
    if k % 2 == 0:
        return "delay", float(rng.uniform(0.1, 0.95)) * typical
    return "staged", float(rng.choice([0.0, 0.001, 0.003, 0.01, 0.2]))


def _killed_step(command: list[str], folder: Path, how: str, seconds: float) -> int:
    """Run ``command`` and SIGKILL it at the moment chosen; its exit code (0: it finished first)."""
    if how == "rename":
        return _run(_kill_at_rename(command)).returncode
    known = set(os.listdir(folder))
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        if how == "delay":
            time.sleep(seconds)
        else:  # wait for the staged file (1 ms polls), then the chosen moment
            deadline = time.monotonic() + 60
            while process.poll() is None and not set(os.listdir(folder)) - known and time.monotonic() < deadline:
                time.sleep(0.001)
            time.sleep(seconds)
        process.kill()  # SIGKILL
    finally:
        process.wait(timeout=60)
    return process.returncode


def test_kill_9_mid_step_leaves_the_trial_whole_or_absent_and_the_session_ends_as_the_uninterrupted_one(
        session, tmp_path):
    started = time.perf_counter()
    run = _new_session(tmp_path / "interrupted", session.pristine_law)
    reference_rows = _rows(session.database)
    typical = float(np.median(session.learn_seconds))
    strace = _strace_kills_at_rename(tmp_path)
    rng = np.random.default_rng(KILL_SEED)
    seen: set[str] = set()
    report = []
    for k in range(TRIALS):
        trial_file = run.folder / f"trial_{k:02d}.csv"
        _play(run.zero_file if k == 0 else run.next_file, trial_file, k)
        # The same machine, seed and input: the same trial as the uninterrupted session's.
        assert trial_file.read_bytes() == session.trial_files[k].read_bytes(), k
        old = run.next_file.read_bytes() if run.next_file.exists() else None
        new = session.next_bytes[k]
        how, seconds = _kill_moment(k, seen, typical, rng, strace=strace)
        command = _learn_command(run.law, trial_file, run.next_file)
        code = _killed_step(command, run.folder, how, seconds)

        # After the kill: a sound log with the trial whole or absent, NEXT.csv old or complete.
        assert _integrity(run.database) in ("ok", "no log yet"), k
        count = _count(run.database)
        assert count in (k, k + 1), (k, count)
        now = run.next_file.read_bytes() if run.next_file.exists() else None
        if count == k + 1:
            assert _rows(run.database)[k] == reference_rows[k], f"trial {k}: a partial or different row"
            assert now in (old, new), f"trial {k}: NEXT.csv is neither the old nor the complete new file"
            outcome = "finished before the kill" if code == 0 else (
                "after rename" if now == new else "after commit, before rename")
        else:
            assert now == old, f"trial {k}: NEXT.csv changed without a commit"
            assert code != 0
            outcome = "before commit"
        seen.add(outcome)

        # The same call again: a fresh step, or NEXT.csv rewritten from the log; after a step that
        # completed (the rename done), a duplicate, refused with exit 2 and nothing written.
        again = _run(command)
        if outcome == "before commit":
            assert again.returncode == 0 and f"trial {k} recorded:" in again.stderr, again.stderr
        elif outcome == "after commit, before rename":
            assert again.returncode == 0, again.stderr
            assert f"trial {k} already recorded; wrote its next input again from the log" in again.stderr
        else:
            assert again.returncode == 2 and f"recorded before, as trial {k}" in again.stderr, again.stderr
        assert run.next_file.read_bytes() == new, f"trial {k}: NEXT.csv differs from the uninterrupted session's"
        assert _count(run.database) == k + 1 and _integrity(run.database) == "ok"
        report.append((k, how, round(seconds, 3), code, outcome, again.returncode))

    print(f"\nkill -9 ({'with' if strace else 'without'} strace; typical optilc learn {typical:.2f} s):")
    for k, how, seconds, code, outcome, again in report:
        print(f"  trial {k}: {how} {seconds:g} s -> exit {code}, {outcome}; the same call again: exit {again}")
    leftovers = sorted(p.name for p in run.folder.iterdir() if p.name.startswith(".next.csv"))
    print(f"staged files left behind by killed steps: {len(leftovers)}; kill test: {time.perf_counter() - started:.1f} s")
    assert "before commit" in seen and seen & {"after commit, before rename", "after rename"}, seen
    if strace:
        assert "after commit, before rename" in seen, seen
    # The whole interrupted session: the same log as the uninterrupted one, the same last NEXT.csv.
    assert _rows(run.database) == reference_rows
    assert run.next_file.read_bytes() == session.next_bytes[-1]
    assert hashlib.sha256(run.next_file.read_bytes()).hexdigest() == reference_rows[-1][-1]


# ---------------------------------------------------------------------------------------------
# 4. optilc status
# ---------------------------------------------------------------------------------------------

def test_status_lists_every_trial_with_the_norms_of_the_log(session):
    shown = _run([OPTILC, "status", str(session.law)])
    assert shown.returncode == 0, shown.stderr
    logged = _query(session.database, "SELECT trial, error_norm, error_rms, error_max FROM trials ORDER BY trial")
    assert f"{len(logged)} trial(s) recorded" in shown.stdout
    table = shown.stdout.splitlines()
    header = next(i for i, line in enumerate(table) if line.startswith("trial "))
    assert re.split(r"\s{2,}", table[header])[:7] == ["trial", "recorded (UTC)", "error 2-norm", "ratio", "rms", "max",
                                                     "simulated 2-norm"], table[header]
    rows = [line.split() for line in table[header + 1:] if line.split() and line.split()[0].isdigit()]
    assert [int(row[0]) for row in rows] == list(range(TRIALS)) == [trial for trial, *_ in logged]
    simulated = json.loads((session.law / "law.json").read_text())["trials"]["error_norm"]
    for row, (trial, norm, rms, peak) in zip(rows, logged):
        # trial, recorded (UTC), error 2-norm, ratio (not on the first row), rms, max, simulated 2-norm
        rest = row[3:] if trial == 0 else row[4:]
        assert row[2] == f"{norm:.4g}", row
        if trial:
            assert row[3] == f"{norm / logged[trial - 1][1]:.3f}", row
        assert rest[:3] == [f"{rms:.4g}", f"{peak:.4g}", f"{simulated[trial]:.4g}"], row
