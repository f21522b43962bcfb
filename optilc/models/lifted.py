"""The lifted (trial-domain) model ``y = H u`` of a sampled LTI system (ILC-NOTES section 2).

A trial of ``samples`` input samples ``u(0) ... u(N-1)`` is paired with the outputs
``y(d) ... y(d+N-1)``, where ``d`` is the *assumed* delay of the learning law. With Markov
parameters ``h_0 = D, h_k = C A^(k-1) B`` the lifted matrix has the blocks

    H[i, j] = h_{d + i - j}   for d + i - j >= 0, else 0,

stacked time-major (all channels of sample 0, then sample 1, ...). When ``d`` equals the true
relative degree ``m`` this is the block lower-triangular Toeplitz matrix of (5.10)-(5.14); when
``d > m`` the blocks ``h_m ... h_{d-1}`` lie *above* the diagonal; when ``d < m`` the diagonal is
zero and no gain makes learning converge.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from optilc.errors import DimensionError, NumericalFailure, SpecError

__all__ = ["DENSE_LIMIT", "DYNAMIC_RANGE_LIMIT", "LiftedSystem", "check_markov", "is_long", "lift", "markov_parameters",
           "poles_text", "toeplitz_blocks", "unstable_poles"]

#: A Markov block whose norm is below this fraction of the largest one counts as zero when the
#: relative degree is read: ss <-> tf conversions leave entries near 1e-17 (ILC-NOTES section 2).
ZERO_MARKOV_RELATIVE_TOLERANCE = 1e-10

#: Largest lifted window (samples x channels) analysed with dense matrices. Longer trials get
#: the structured certificate of a per-sample gain (:func:`optilc.analysis.long_trial_convergence`), which
#: never forms H (DESIGN.md numerical rules).
DENSE_LIMIT = 1500

#: Largest ratio of the largest Markov block to the first non-zero one that lifted algebra in
#: float64 (16 digits) can resolve: beyond it an unstable loop's lifted model is rounding noise.
DYNAMIC_RANGE_LIMIT = 1.0 / np.finfo(float).eps


@dataclass(frozen=True)
class LiftedSystem:
    """Lifted model of one trial, ``y(d .. d+N-1) = H u(0 .. N-1)``.

    Attributes
    ----------
    markov : (K, ny, nu) ndarray
        Markov parameters ``h_0 ... h_{K-1}``; ``h_k = 0`` is assumed for ``k >= K``.
    samples : int
        Number of input samples ``N`` in the lifted window.
    delay : int
        Assumed delay ``d`` used to pair inputs with outputs.
    relative_degree : int
        True index of the first non-zero Markov block.
    dt : float or None
        Sample time in seconds, when known.
    """

    markov: np.ndarray
    samples: int
    delay: int
    relative_degree: int
    dt: float | None = None
    source: str = field(default="markov parameters", compare=False)

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return self.markov.shape[1]

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return self.markov.shape[2]

    @property
    def first_markov(self) -> np.ndarray:
        """``h_d``, the (ny, nu) diagonal block of H for the assumed delay ``d``."""
        return self.markov_block(self.delay)

    def markov_block(self, index: int) -> np.ndarray:
        """Markov block ``h_index`` as an (ny, nu) array (zero beyond the stored ones)."""
        if 0 <= index < self.markov.shape[0]:
            return self.markov[index]
        return np.zeros((self.ny, self.nu))

    def markov_range(self, start: int, count: int) -> np.ndarray:
        """(count, ny, nu) Markov blocks ``h_start ... h_{start+count-1}`` (zero beyond the data)."""
        blocks = np.zeros((count, self.ny, self.nu))
        available = self.markov[start:start + count]
        blocks[: available.shape[0]] = available
        return blocks

    @cached_property
    def H(self) -> np.ndarray:
        """(samples*ny, samples*nu) ndarray: the dense lifted matrix (analysis of small N only)."""
        return toeplitz_blocks(self.markov, self.samples, offset=self.delay)

    def apply(self, u: np.ndarray) -> np.ndarray:
        """Apply H to an input trial without forming H (convolution with the Markov blocks).

        Parameters
        ----------
        u : (samples, nu) ndarray
            Input samples ``u(0 .. N-1)``.

        Returns
        -------
        (samples, ny) ndarray
            ``y(d .. d+N-1)`` as the lifted model predicts it.
        """
        u = np.asarray(u, dtype=float).reshape(self.samples, self.nu)
        n = self.samples
        y = np.zeros((n, self.ny))
        # y(d+i) = sum_j h_{d+i-j} u(j): convolve every (output, input) channel pair.
        kernel = self.markov_range(0, self.delay + n)
        from scipy.signal import oaconvolve

        for out in range(self.ny):
            for inp in range(self.nu):
                full = oaconvolve(kernel[:, out, inp], u[:, inp])
                y[:, out] += full[self.delay : self.delay + n]
        return y


def toeplitz_blocks(markov: np.ndarray, samples: int, *, offset: int = 0) -> np.ndarray:
    """Block Toeplitz matrix with blocks ``markov[offset + i - j]`` (zero outside the data).

    Parameters
    ----------
    markov : (K, ny, nu) ndarray
        Blocks ``h_0 ... h_{K-1}``.
    samples : int
        Number of block rows and columns.
    offset : int
        Index of the diagonal block; blocks with negative index are zero.

    Returns
    -------
    (samples*ny, samples*nu) ndarray
        Time-major stacked lifted matrix.
    """
    count, ny, nu = markov.shape
    rows = np.arange(samples)[:, None]
    cols = np.arange(samples)[None, :]
    index = offset + rows - cols
    valid = (index >= 0) & (index < count)
    blocks = np.zeros((samples, samples, ny, nu))
    blocks[valid] = markov[index[valid]]
    return blocks.transpose(0, 2, 1, 3).reshape(samples * ny, samples * nu)


def markov_parameters(system, count: int, *, what: str = "the system") -> np.ndarray:
    """First ``count`` Markov parameters of a discrete python-control system.

    Computed from the state-space matrices, ``h_0 = D``, ``h_k = C A^(k-1) B``, not from
    ``impulse_response`` (unit-area in discrete time: it returns ``h_k / dt``).

    Parameters
    ----------
    system : control.StateSpace or control.TransferFunction
        Discrete-time LTI system (``system.dt`` not 0 or None).
    count : int
        How many parameters.
    what : str
        The system in words, for the error message (``"the closed loop u_ff -> y"``).

    Returns
    -------
    (count, ny, nu) ndarray

    Raises
    ------
    NumericalFailure
        A parameter is not finite (an unstable system overflows float64; the message names its
        poles outside the unit circle).
    """
    import control

    if isinstance(system, (control.TransferFunction, control.StateSpace)):
        with np.errstate(over="ignore", invalid="ignore"):
            markov = (_tf_markov if isinstance(system, control.TransferFunction) else _ss_markov)(system, count)
        if not np.all(np.isfinite(markov)):
            _not_finite(markov, system, what)
        return markov
    raise SpecError(
        f"expected a python-control TransferFunction or StateSpace, got {type(system).__name__}"
    )


def _ss_markov(system, count: int) -> np.ndarray:
    a, b, c, d = (np.asarray(m, dtype=float) for m in (system.A, system.B, system.C, system.D))
    markov = np.zeros((count, c.shape[0], b.shape[1]))
    markov[0] = d
    column = b
    for k in range(1, count):
        markov[k] = c @ column
        column = a @ column
    return markov


def unstable_poles(system) -> np.ndarray:
    """Poles of a discrete python-control system outside the unit circle, largest first (empty if none)."""
    try:
        poles = np.asarray(system.poles(), dtype=complex)
    except (ValueError, np.linalg.LinAlgError):  # non-finite coefficients
        return np.array([], dtype=complex)
    outside = poles[np.isfinite(poles) & (np.abs(poles) > 1.0 + 1e-9)]
    return outside[np.argsort(-np.abs(outside))]


def poles_text(poles: np.ndarray, limit: int = 4) -> str:
    def one(pole):
        return f"{pole.real:.4g}" if abs(pole.imag) < 1e-12 * max(abs(pole), 1.0) else f"{pole.real:.4g}{pole.imag:+.4g}j"

    shown = [one(pole) for pole in poles[:limit] if pole.imag >= -1e-12 * max(abs(pole), 1.0)]
    more = f" and {poles.size - limit} more" if poles.size > limit else ""
    return f"pole{'s' if poles.size > 1 else ''} at {', '.join(shown)}{more} (|z| > 1)"


def _not_finite(markov: np.ndarray, system, what: str):
    """Raise the NumericalFailure of Markov parameters that are not finite."""
    finite = np.isfinite(markov.reshape(markov.shape[0], -1)).all(axis=1)
    first = int(np.flatnonzero(~finite)[0])
    poles = unstable_poles(system)
    if poles.size:
        raise NumericalFailure(
            f"{what} is unstable: {poles_text(poles)}; its Markov parameters overflow float64 from h_{first} on "
            f"(|z|^k passes 1e308), so the lifted model and the trials are not finite. Stabilise the loop (the "
            "feedback controller), or shorten the trial")
    raise NumericalFailure(f"{what}: Markov parameter h_{first} is not finite (coefficients too large for "
                           "float64, or a sample time that makes the discretised model overflow)")


def check_markov(markov: np.ndarray, system, *, what: str, order: int | None = None) -> np.ndarray | None:
    """Refuse Markov parameters whose dynamic range float64 cannot resolve; the unstable poles otherwise.

    Parameters
    ----------
    markov : (K, ny, nu) ndarray
        Finite Markov parameters of ``system`` (from :func:`markov_parameters`).
    system : control.TransferFunction or control.StateSpace
    what : str
        The system in words, for the message.
    order : int, optional
        Its state dimension (see :func:`relative_degree`).

    Returns
    -------
    ndarray or None
        The poles outside the unit circle when the system is unstable but its lifted model is
        still resolvable (a short trial: defined, the caller may warn), None when stable.

    Raises
    ------
    NumericalFailure
        The largest block exceeds the first non-zero one by more than :data:`DYNAMIC_RANGE_LIMIT`.
    """
    poles = unstable_poles(system)
    if not poles.size:
        return None
    norms = np.linalg.norm(markov.reshape(markov.shape[0], -1), axis=1)
    if order is None:  # without the order, the first block that is not zero
        nonzero = norms[norms > 0]
    else:  # as relative_degree reads it: h_0 .. h_order, round-off aside
        head = norms[: order + 1]
        nonzero = head[head > ZERO_MARKOV_RELATIVE_TOLERANCE * head.max(initial=0.0)]
    first = float(nonzero[0]) if nonzero.size else 0.0
    largest = float(norms.max(initial=0.0))
    if first > 0 and largest / first > DYNAMIC_RANGE_LIMIT:
        resolvable = int(np.flatnonzero(norms > DYNAMIC_RANGE_LIMIT * first)[0])
        raise NumericalFailure(
            f"{what} is unstable: {poles_text(poles)}; over the {norms.size} Markov parameters the trial needs, "
            f"they grow from {first:.3g} to {largest:.3g}, beyond the {DYNAMIC_RANGE_LIMIT:.1e} float64 can resolve "
            f"(from h_{resolvable} on): the certificate and the trials would be rounding noise. Stabilise the loop "
            f"(the feedback controller), or shorten the trial to about {max(resolvable // 2, 1)} samples")
    return poles


def _tf_markov(system, count: int) -> np.ndarray:
    from scipy.signal import lfilter

    ny, nu = system.noutputs, system.ninputs
    markov = np.zeros((count, ny, nu))
    impulse = np.zeros(count)
    impulse[0] = 1.0
    for out in range(ny):
        for inp in range(nu):
            num = _trim_leading(np.atleast_1d(np.asarray(system.num[out][inp], dtype=float)))
            den = _trim_leading(np.atleast_1d(np.asarray(system.den[out][inp], dtype=float)))
            if len(num) > len(den):
                raise SpecError(
                    f"transfer function ({out}, {inp}) is not causal: numerator degree "
                    f"{len(num) - 1} exceeds denominator degree {len(den) - 1}"
                )
            # H(z) = num(z)/den(z) = z^-n num(z) / (z^-n den(z)): coefficients in powers of z^-1.
            padded = np.concatenate([np.zeros(len(den) - len(num)), num])
            markov[:, out, inp] = lfilter(padded, den, impulse)
    return markov


def _trim_leading(coefficients: np.ndarray) -> np.ndarray:
    """Drop leading coefficients that are round-off (below 1e-12 of the largest)."""
    scale = np.max(np.abs(coefficients)) if coefficients.size else 0.0
    if scale == 0.0:
        return np.zeros(1)
    keep = np.flatnonzero(np.abs(coefficients) > 1e-12 * scale)
    return coefficients[keep[0] :]


def relative_degree(markov: np.ndarray, *, order: int | None = None) -> int:
    """Index of the first Markov block whose norm is not negligible.

    Parameters
    ----------
    markov : (K, ny, nu) ndarray
    order : int, optional
        State dimension of the system the parameters come from. Only ``h_0 .. h_order`` are
        then read (if those vanish, all do, by Cayley-Hamilton), so the growing Markov
        parameters of an unstable system cannot make the early ones look negligible.

    Raises
    ------
    SpecError
        If every Markov block is zero.
    """
    if order is not None:
        markov = markov[: order + 1]
    norms = np.linalg.norm(markov.reshape(markov.shape[0], -1), axis=1)
    if not np.all(np.isfinite(norms)):
        raise NumericalFailure("the Markov parameters are not finite: the relative degree cannot be read")
    scale = norms.max(initial=0.0)
    if scale == 0.0:
        raise SpecError("all Markov parameters are zero: the system has no effect on the output")
    return int(np.flatnonzero(norms > ZERO_MARKOV_RELATIVE_TOLERANCE * scale)[0])


def lift(system, samples: int, *, delay: int | None = None) -> LiftedSystem:
    """Lift a discrete LTI system, or Markov data, over a trial of ``samples`` inputs.

    Parameters
    ----------
    system : control.TransferFunction, control.StateSpace, or array_like
        A discrete python-control system, or Markov parameters ``h_0, h_1, ...`` of shape (K,)
        (SISO) or (K, ny, nu); given data are treated as an FIR system (``h_k = 0`` for
        ``k >= K``).
    samples : int
        Number of input samples ``N`` in the lifted window (for a trial of ``n`` samples and
        delay ``d`` this is usually ``n - d``: the last ``d`` inputs reach no output in the trial).
    delay : int, optional
        Assumed delay ``d``; default the true relative degree ``m``. ``d > m`` gives H with
        entries above the diagonal, ``d < m`` a zero diagonal (ILC-NOTES section 2).

    Returns
    -------
    LiftedSystem
        With ``H`` of shape (samples*ny, samples*nu), ``markov``, ``delay``, ``relative_degree``.

    Raises
    ------
    SpecError
        For a continuous-time system (give ``dt`` and discretise first), a negative delay,
        a non-positive number of samples, or all-zero Markov parameters.
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise SpecError(f"samples: expected a positive integer, got {samples!r}")
    if delay is not None and (isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0):
        raise SpecError(f"delay: expected a non-negative integer or None, got {delay!r}")
    samples = int(samples)
    dt, source, markov, order = _markov_from(system, samples, delay)
    degree = relative_degree(markov, order=order)
    used_delay = degree if delay is None else int(delay)
    if markov.shape[0] < used_delay + samples and source != "markov parameters":
        markov = markov_parameters(system, used_delay + samples)
    return LiftedSystem(
        markov=markov, samples=samples, delay=used_delay, relative_degree=degree, dt=dt, source=source
    )


def _markov_from(system, samples: int, delay: int | None):
    """Return (dt, description, markov) for a python-control system or Markov data."""
    import control

    if isinstance(system, (control.TransferFunction, control.StateSpace)):
        if not system.isdtime(strict=True):
            raise SpecError(
                "lift needs a discrete-time system; this one is continuous: give dt and "
                "discretise it first, e.g. control.sample_system(sys, dt, method='zoh')"
            )
        order = system.nstates if isinstance(system, control.StateSpace) else _tf_order(system)
        # Enough parameters to see the relative degree (at most the order) and fill H.
        count = max(order + 1, 1) + samples + (delay or 0)
        dt = None if system.dt is True else float(system.dt)
        return dt, type(system).__name__, markov_parameters(system, count), order
    markov = np.asarray(system, dtype=float)
    if markov.ndim == 1:
        markov = markov[:, None, None]
    if markov.ndim != 3 or markov.shape[0] == 0:
        raise DimensionError(
            f"Markov parameters: expected an array of shape (K,) or (K, ny, nu), got shape "
            f"{np.shape(system)}"
        )
    if not np.all(np.isfinite(markov)):
        raise SpecError("Markov parameters: expected finite numbers, got NaN or inf")
    return None, "markov parameters", markov, None


def _tf_order(system) -> int:
    return max(len(np.atleast_1d(den)) - 1 for row in system.den for den in row)


def is_long(lifted: LiftedSystem) -> bool:
    """True when the lifted window is too long for dense analysis (see DENSE_LIMIT)."""
    return lifted.samples * max(lifted.ny, lifted.nu) > DENSE_LIMIT
