"""A design model from one recorded, excited trial: delay and Markov parameters (``optilc identify TRIAL.csv``).

A machine records one trial from rest with an exciting input (white noise, a multisine) in a
trial file (:mod:`optilc.machine.trial_files`): ``t``, ``y`` (or ``y1, y2, ...``) and the input
applied. :func:`identify` fits the Markov parameters by least squares with
:func:`optilc.analysis.markov_estimation.estimate_markov` (``y = T(u) h + e``, standard errors
from the residual, the delay as the first parameter significant at ``confidence``) and returns
an :class:`IdentifiedPlant`, whose :meth:`~IdentifiedPlant.yaml_text` is a ``plant`` section of
``kind: markov`` that a spec can use as its design model.

Which map is identified depends on the input recorded:

- ``u``, the total plant input (feed-forward plus feedback, as applied): the **plant** ``u -> y``.
  Used with the spec's own ``feedback``. With feedback in the loop during the trial ``u``
  carries the measurement noise fed back, which biases least squares (closed-loop
  identification; Ljung, *System Identification*, 2nd ed., section 13.4); the bias is small
  when the excitation dominates the noise.
- else ``u_ff``, the feed-forward: the map ``u_ff -> y`` of the **whole loop**, the design map
  with the loop's feedback included. The spec using it should then have no ``feedback`` section
  (the feedback is inside the model). A recorded ``u_fb`` is not added to ``u_ff``: actuator
  limits and input disturbances would make that sum differ from what the plant got.

The sample time is read off ``t``, which must be a uniform grid (steps within
:data:`GRID_TOLERANCE` of their mean). The number of Markov parameters defaults to
:func:`default_parameters`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.analysis.markov_estimation import MarkovEstimate, estimate_markov
from optilc.design.plants import markov_column_names
from optilc.errors import SpecError
from optilc.machine.trial_files import TrialFile, TrialFileError, read_trial

__all__ = ["GRID_TOLERANCE", "MAX_DEFAULT_PARAMETERS", "MAX_REGRESSOR_ENTRIES", "IdentifiedPlant", "default_parameters",
           "identify"]

#: Largest deviation of a time step from the mean step, relative to it: a machine's clock may
#: jitter and its log round the times; beyond 0.1 % the samples are not the uniform grid the
#: Markov model assumes.
GRID_TOLERANCE = 1e-3
#: The default number of Markov parameters is at most this (see :func:`default_parameters`).
MAX_DEFAULT_PARAMETERS = 200
#: Largest least-squares regressor (samples x parameters x inputs numbers; 8 bytes each, and the
#: SVD holds a few copies): 2^24 numbers are 128 MiB a copy.
MAX_REGRESSOR_ENTRIES = 2 ** 24
#: Share of the last parameters checked for significance: a significant one there says the
#: impulse response had not died out within K.
TAIL_SHARE = 0.1


def default_parameters(samples: int, inputs: int) -> int:
    """The default number K of Markov parameters for a trial of ``samples`` samples and ``inputs`` inputs.

    ``K = max(1, min(samples // (4 * inputs), MAX_DEFAULT_PARAMETERS))``:

    - ``samples // (4 * inputs)`` keeps the least-squares problem four times overdetermined per
      output, so at least 3/4 of the samples are residual degrees of freedom: the noise estimate
      and the standard errors (hence the delay test) rest on many samples, and the convolution
      regressor stays well conditioned for a white excitation;
    - ``MAX_DEFAULT_PARAMETERS`` (200) caps the model where a design usually needs it: an FIR
      model of 200 states is cheap for every analysis (its zeros take well under a second, far
      inside the spec's limit of 2000), and the regressor of a long trial stays small.

    The model assumes ``h_k = 0`` for ``k >= K``; when the estimate's last parameters are still
    significant (:attr:`IdentifiedPlant.tail_significant`), ask for more.
    """
    return max(1, min(samples // (4 * inputs), MAX_DEFAULT_PARAMETERS))


@dataclass(frozen=True, eq=False)
class IdentifiedPlant:
    """Markov parameters estimated from one recorded trial, and the plant section they make.

    Attributes
    ----------
    estimate : MarkovEstimate
        The least-squares estimate (parameters, standard errors, delay, noise).
    dt : float
        Sample time read off the trial's ``t``, s.
    source : str
        The trial file as named.
    input_name : str
        ``"u"`` (the plant ``u -> y`` was identified) or ``"u_ff"`` (the loop ``u_ff -> y``).
    sha256 : str
        Hex SHA-256 of the trial file.
    parameters_choice : str
        How the number of parameters was chosen, in words.
    """

    estimate: MarkovEstimate
    dt: float
    source: str
    input_name: str
    sha256: str
    parameters_choice: str

    @property
    def outputs(self) -> int:
        return int(self.estimate.markov.shape[1])

    @property
    def inputs(self) -> int:
        return int(self.estimate.markov.shape[2])

    @property
    def markov(self) -> np.ndarray:
        """(K, ny, nu) parameters of the model: the estimate, with ``h_0 .. h_{d-1}`` set to 0.

        The lags before the estimated delay ``d`` are not distinguishable from zero at the
        estimate's confidence; written as zero, the model's relative degree is ``d`` (a noisy
        ``h_0 != 0`` would make it 0 and give the model a feedthrough it has no evidence for).
        """
        markov = np.array(self.estimate.markov)
        markov[: self.estimate.delay] = 0.0
        return markov

    @property
    def tail_significant(self) -> bool:
        """True when a parameter among the last :data:`TAIL_SHARE` of them is significant (K may be too small)."""
        count = self.estimate.parameters
        tail = max(1, int(np.ceil(TAIL_SHARE * count)))
        return count > 1 and bool(self.estimate.significant[count - tail:].any())

    @property
    def map_words(self) -> str:
        """Which map was identified, in words."""
        if self.input_name == "u":
            return "the plant u -> y (the recorded total plant input u)"
        return ("the loop u_ff -> y (no u recorded, so the recorded feed-forward u_ff): the design map with the "
                "loop's feedback included")

    def plant_section(self, *, csv: str | None = None) -> dict:
        """The ``plant`` section ``{"kind": "markov", "dt": ..., "markov": [...]}`` (rows and channels for MIMO).

        With ``csv``, ``markov`` is that file name instead (the file :meth:`csv_text` writes).
        """
        markov = self.markov
        section = {"kind": "markov", "dt": self.dt}
        if csv is not None:
            section["markov"] = csv
            if (self.outputs, self.inputs) != (1, 1):
                section["outputs"], section["inputs"] = self.outputs, self.inputs
        elif (self.outputs, self.inputs) == (1, 1):
            section["markov"] = [float(value) for value in markov[:, 0, 0]]
        else:
            section["outputs"], section["inputs"] = self.outputs, self.inputs
            section["markov"] = [[float(value) for value in block.ravel()] for block in markov]
        return section

    def comments(self) -> list[str]:
        """Where the model came from, as ``#`` comment lines: the trial file and its sha256, the map, the
        estimated delay, the number of parameters and the noise."""
        e = self.estimate
        noise = ", ".join(f"{value:.4g}" for value in e.noise_std)
        source = (f"estimated from the residual ({e.samples - e.parameters * self.inputs} degrees of freedom)"
                  if e.noise_std_estimated else "given")
        use = ("A spec using this model should have no feedback section: the feedback is inside it."
               if self.input_name == "u_ff" else "The plant alone: a feedback controller of the machine goes in the "
               "spec's feedback section.")
        lines = [
            "Design model identified by optilc identify from one recorded, excited trial:",
            f"  trial file: {self.source}",
            f"  sha256:     {self.sha256}",
            f"  samples:    {e.samples}, dt = {self.dt!r} s (read off t)",
            f"Map identified: {self.map_words}.",
            f"  {use}",
            f"Estimated delay: {e.delay} sample(s): h_{e.delay} is the first Markov parameter significant at "
            f"{100 * e.confidence:.3g} % confidence (|h| > {e.z:.3g} standard errors);",
            f"  h_{e.delay} = {_matrix_text(e.first_markov)} +/- {_matrix_text(e.standard_errors[e.delay])} "
            "(1 standard error)",
        ]
        if e.delay > 0:
            hidden = "h_0 is" if e.delay == 1 else f"h_0 .. h_{e.delay - 1} are"
            lines.append(f"  {hidden} within the noise and written as 0 (small, not shown to be zero).")
        lines.append(f"Markov parameters: K = {e.parameters} ({self.parameters_choice}); the model takes h_k = 0 for "
                     "k >= K.")
        if self.tail_significant:
            lines.append(f"  WARNING: some of the last {max(1, int(np.ceil(TAIL_SHARE * e.parameters)))} parameters "
                         "are still significant: the impulse response may not have died out; identify with more "
                         "parameters.")
        lines += [f"Noise std (per output): {noise}, {source}.",
                  f"Regressor condition number: {e.condition_number:.3g}."]
        return [f"# {line}" for line in lines]

    def yaml_text(self, *, csv: str | None = None) -> str:
        """The plant section as a YAML document, with :meth:`comments` saying where it came from.

        Numbers are written so that they read back as the same floats (shortest round-trip text,
        with a decimal point so every YAML 1.1 reader takes them for numbers). With ``csv`` the
        section names that file (written by :meth:`csv_text`) instead of listing the parameters.
        """
        section = self.plant_section(csv=csv)
        lines = [*self.comments(), "kind: markov", f"dt: {_number(self.dt)}"]
        if csv is not None:
            import json

            lines += [f"outputs: {self.outputs}", f"inputs: {self.inputs}"] if "outputs" in section else []
            lines.append(f"markov: {json.dumps(csv)}")  # quoted: a name with '#' or ': ' stays one string
        elif "outputs" in section:
            lines += [f"outputs: {section['outputs']}", f"inputs: {section['inputs']}", "markov:"]
            lines += [f"  - [{', '.join(_number(value) for value in row)}]   # h_{k}"
                      for k, row in enumerate(section["markov"])]
        else:
            lines.append("markov: [" + _wrapped([_number(value) for value in section["markov"]]) + "]")
        return "\n".join(lines) + "\n"

    def csv_text(self) -> str:
        """The Markov parameters as the CSV file a ``kind: markov`` section reads (``markov: FILE.csv``).

        One row per lag, h_0 first, under the header ``h`` (SISO) or ``h11, h12, ...`` (MIMO, row-major),
        after :meth:`comments`; numbers as ``repr(float)``, so the file reads back bit for bit.
        """
        lines = [*self.comments(), ",".join(markov_column_names(self.outputs, self.inputs))]
        lines += [",".join(repr(float(value)) for value in block.ravel()) for block in self.markov]
        return "\n".join(lines) + "\n"

    def summary(self) -> str:
        """One line for the CLI."""
        e = self.estimate
        what = "plant u -> y" if self.input_name == "u" else "loop u_ff -> y (feedback included)"
        first = e.first_markov
        se = e.standard_errors[e.delay]
        value = (f"h_{e.delay} = {first[0, 0]:.4g} +/- {se[0, 0]:.2g}" if first.size == 1 else
                 f"|h_{e.delay}| = {np.linalg.norm(first, 2):.4g}")
        tail = "; the last parameters are still significant: try more" if self.tail_significant else ""
        noise = ", ".join(f"{s:.3g}" for s in e.noise_std)
        return (f"identified the {what} from {self.source}: delay {e.delay}, {e.parameters} Markov parameters, "
                f"{value}, noise std {noise} ({e.samples} samples, dt = {self.dt:g} s){tail}")


def identify(trial_path, *, parameters: int | None = None, confidence: float = 0.99) -> IdentifiedPlant:
    """Identify the delay and Markov parameters from one recorded trial (module docstring: which map).

    Parameters
    ----------
    trial_path : str or path-like
        Trial file with ``t``, ``y``/``y1..`` and ``u``/``u1..`` or ``u_ff``/``u_ff1..``
        (:func:`~optilc.machine.trial_files.read_trial`); recorded from rest.
    parameters : int, optional
        Number K of Markov parameters ``h_0 .. h_{K-1}`` (default :func:`default_parameters`).
    confidence : float
        Two-sided confidence of the delay test, in (0, 1).

    Returns
    -------
    IdentifiedPlant

    Raises
    ------
    TrialFileError
        The file breaks a trial-file rule, has no input column, a non-uniform time grid, too
        few samples for K, an input that does not excite, or no significant parameter.
    SpecError
        ``parameters`` or ``confidence`` out of range, or a regressor above
        :data:`MAX_REGRESSOR_ENTRIES` numbers.
    """
    trial = read_trial(trial_path, required=("y",), optional=("u_ff", "u_fb", "u"))
    name = str(trial_path)
    input_name = "u" if trial.signal("u") is not None else "u_ff"
    u = trial.signal(input_name)
    if u is None:
        raise TrialFileError(f"expected an input column: u (or u1, u2, ...; the total plant input, to identify the "
                             f"plant u -> y) or u_ff (the feed-forward, to identify the loop u_ff -> y), got neither; "
                             f"the header has {', '.join(trial.columns)}", path=name)
    dt = _uniform_step(trial, name=name)
    nu = u.shape[1]
    if parameters is None:
        count, choice = default_parameters(trial.samples, nu), "the default min(N // (4 inputs), 200)"
    else:
        count, choice = parameters, "as asked"
    if isinstance(count, int) and not isinstance(count, bool) and count * nu * trial.samples > MAX_REGRESSOR_ENTRIES:
        fits = max(1, MAX_REGRESSOR_ENTRIES // (nu * trial.samples))
        raise SpecError(f"expected a least-squares regressor of at most {MAX_REGRESSOR_ENTRIES} numbers, got "
                        f"{trial.samples} samples x {count} parameters x {nu} input(s); ask for at most {fits} "
                        "parameters or record a shorter trial", path="parameters")
    try:
        estimate = estimate_markov(u, trial.signal("y"), parameters=count, confidence=confidence)
    except SpecError as error:
        if error.path == "u":  # what the data cannot give
            raise TrialFileError(f"{error.message} (input {input_name!r})", path=name) from None
        raise
    return IdentifiedPlant(estimate=estimate, dt=dt, source=name, input_name=input_name, sha256=trial.sha256,
                           parameters_choice=choice)


def _uniform_step(trial: TrialFile, *, name: str) -> float:
    """The sample time of a uniform ``t`` (12 significant digits), or a TrialFileError naming the first odd step."""
    t = trial.t
    step = (t[-1] - t[0]) / (t.size - 1)
    steps = np.diff(t)
    off = np.abs(steps - step) > GRID_TOLERANCE * step
    if off.any():
        k = int(np.flatnonzero(off)[0])
        raise TrialFileError(f"column 't': expected a uniform time grid (steps within {100 * GRID_TOLERANCE:g} % of "
                             f"their mean {step:.6g} s), got a step of {steps[k]:.6g} s from row {k + 1} to row "
                             f"{k + 2}", path=name)
    return float(f"{step:.12g}")


def _number(value: float) -> str:
    """Shortest round-trip text of a float, with a decimal point (``1e-05`` -> ``1.0e-05``: YAML 1.1 reads it)."""
    text = repr(float(value))
    if "e" in text and "." not in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}.0e{exponent}"
    return text


def _wrapped(items: list[str], per_line: int = 6) -> str:
    """Items of a flow sequence, ``per_line`` to a line (continuation lines indented)."""
    chunks = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
    return ",\n  ".join(chunks)


def _matrix_text(block: np.ndarray) -> str:
    if block.size == 1:
        return f"{float(block.ravel()[0]):.4g}"
    return "[" + "; ".join(", ".join(f"{value:.4g}" for value in row) for row in block) + "]"
