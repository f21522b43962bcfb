"""The frequency-domain certificate of an LTI learning law: ``max_w sigma_max(Q (I - L P))`` against 1.

A law ``u <- Q (u + L e)`` whose filters are LTI acts, on a long trial, on each frequency by its
symbol (ILC-NOTES sections 3-4 and 10, the frequency-domain ILC theorem)::

    error iteration (no Q):   M(w) = I - P(e^jw) L(e^jw)              (ny x ny)
    input iteration (a Q):    M(w) = Q(e^jw) - Q(e^jw) L(e^jw) P(e^jw)  (nu x nu)

with ``P(e^jw) = sum_k h_{d+k} e^{-jwk}`` the symbol of the lifted H with the delay removed (the
first ``n`` Markov blocks of the window). ``sup_w sigma_max(M(w)) < 1`` is the condition of the
infinite-length trial and the per-frequency contraction per trial (SISO: ``|Q (1 - L P)|``).

The symbols are computed **from the law's own parameters** (:func:`law_symbol`), never from its
lifted matrices, so the certificate costs O(F) memory for F frequencies at any trial length:

- ``p_type``: ``L = eta`` (scalar or per-sample matrix); ``previous_feedback``:
  ``L = gain e^{jw (shift - d)} K(e^jw)``; ``q_filter``: ``L = (gp + gd) - gd e^{-jw}`` and the
  zero-phase ``Q = |T(e^jw)|^2``; ``fir``: its taps (and Q); ``model_inverse``: its
  ``frequency_response`` and ``q_response``;
- ``gradient`` (fixed beta): ``L = beta P_d(e^jw)^H``, the symbol of ``beta H'`` (the adjoint);
- ``norm_optimal`` (and the unconstrained form of ``constrained``): with
  ``W = qe P_d^H P_d + s I``, ``Q L = (W + r I)^{-1} qe P_d^H`` and ``Q = (W + r I)^{-1} W``: on the
  design model ``M(w) = s (qe P_d^H P_d + (s + r) I)^{-1}``. This is the symbol of the interior of
  the trial: the lifted operator ``(H'H + s I)^{-1} H'`` is not Toeplitz near the trial's ends.

``P_d`` is the design model's symbol (the law was built on it); ``P`` is the plant the factor is
evaluated on: the design model, or a drawn / covered plant of the uncertainty set. Other linear
laws (``lifted``, a ``constrained`` law's ... ) fall back to the symbol read from the middle row of
their dense lifted matrices (short windows only, SISO).

For finite N this is not a proof by itself (ILC-NOTES section 10): the lifted certificate
(:func:`optilc.certify`) gives rho and ||M||_2 of the N-sample operator; for laws whose lifted
iteration matrix is the Toeplitz section of its symbol (causal Toeplitz factors: p_type,
previous_feedback with ``shift <= d``, a causal FIR without Q, the assumed delay equal to the
relative degree) the supremum bounds ``||M||_2`` of every window (a Toeplitz section is never
larger than the supremum of its symbol), up to the sampling of the grid.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["FrequencyView", "LawSymbol", "frequency_view", "iteration_symbol", "law_symbol", "plant_symbol",
           "q_product_bound", "symbol_grid"]

#: Frequencies of the plotted curves, uniform on [0, pi] rad/sample, both ends included (POINTS + 1).
POINTS = 512

#: The certificate's grid: at least this many FFT bins over [0, 2 pi) ...
MIN_GRID = 8192

#: ... and at least this many per window sample (8 n rounded up to a power of two).
GRID_OVERSAMPLING = 8


def symbol_grid(window: int) -> int:
    """FFT length L of the certificate's grid for an ``n``-sample window: a power of two >= max(8192, 8 n).

    The grid is ``w_l = 2 pi l / L`` on [0, pi] (``L/2 + 1`` points, both ends), a multiple of the plot grid.
    """
    return max(MIN_GRID, GRID_OVERSAMPLING * 2 ** int(np.ceil(np.log2(max(window, 1)))))


def plant_symbol(lifted, length: int) -> np.ndarray:
    """``P(e^jw) = sum_{k=-d}^{n-1} h_{d+k} e^{-jwk}`` on the grid of ``length`` (rfft bins 0 .. L/2): (L/2+1, ny, nu).

    The blocks the lifted window H holds (``H_ij = h_{d+i-j}``); the terms ``k < 0`` vanish unless the
    assumed delay d exceeds the relative degree (then H has blocks above its diagonal).
    """
    d = lifted.delay
    if d <= lifted.relative_degree:
        return np.fft.rfft(lifted.markov_range(d, lifted.samples), n=length, axis=0)
    taps = lifted.markov_range(0, d + lifted.samples)
    frequencies = 2 * np.pi * np.arange(length // 2 + 1) / length
    return np.fft.rfft(taps, n=length, axis=0) * np.exp(1j * d * frequencies)[:, None, None]


@dataclass(frozen=True)
class LawSymbol:
    """The symbols of a law ``u <- Q (u + L e)`` on a frequency grid.

    Attributes
    ----------
    ql : (F, nu, ny) complex ndarray
        ``Q(e^jw) L(e^jw)`` (``L`` itself when there is no Q).
    q : (F, nu, nu) complex ndarray or None
        ``Q(e^jw)``; None: no Q-filter (the error iteration ``I - P L`` is certified).
    source : str
        Where the symbols came from: ``"law parameters"`` or ``"lifted matrix (middle row)"``.
    caveat : str or None
        What the symbol leaves out (the interior of the trial for norm-optimal laws).
    """

    ql: np.ndarray
    q: np.ndarray | None
    source: str = "law parameters"
    caveat: str | None = None

    @property
    def domain(self) -> str:
        return "error" if self.q is None else "input"


def iteration_symbol(symbol: LawSymbol, plant: np.ndarray) -> np.ndarray:
    """``M(w)``: ``I - P L`` (no Q, (F, ny, ny)) or ``Q - Q L P`` ((F, nu, nu)) for the plant symbol ``P`` (F, ny, nu)."""
    if symbol.q is None:
        return np.eye(plant.shape[1])[None] - plant @ symbol.ql
    return symbol.q - symbol.ql @ plant


def _extreme_values(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frequency ``sigma_max(M(w))`` and ``rho(M(w))``, (F,) each."""
    if M.shape[1:] == (1, 1):
        magnitude = np.abs(M[:, 0, 0])
        return magnitude, magnitude
    return (np.linalg.svd(M, compute_uv=False)[:, 0],
            np.max(np.abs(np.linalg.eigvals(M)), axis=1))


@dataclass(frozen=True)
class FrequencyView:
    """The frequency certificate ``sigma_max(M(w))`` (SISO ``|Q (1 - L P)|``) for the design model and other plants.

    Attributes
    ----------
    frequencies : (POINTS + 1,) ndarray
        rad/sample, 0 ... pi (``/ dt`` gives rad/s): the grid of the plotted curves.
    curves : dict of str to (POINTS + 1,) ndarray
        Model label (``"design model"``, ``"drawn plant 1"``, ``"covered plant 1"``, ...) ->
        ``sigma_max(M(w))`` on :attr:`frequencies`.
    computed : bool
    reason : str or None
        Why not computed (a non-linear law or loop, a law whose lifted matrices are not Toeplitz).
    peaks : dict of str to float
        Model label -> ``max_w sigma_max(M(w))`` on the certificate's fine grid (``grid`` points).
    radius_peaks : dict of str to float
        Model label -> ``max_w rho(M(w))`` on the fine grid (equal to ``peaks`` for SISO).
    domain : str or None
        ``"error"`` (``M = I - P L``) or ``"input"`` (``M = Q (I - L P)``).
    grid : int
        Frequencies of the fine grid on [0, pi] (``L/2 + 1`` of an FFT of length L).
    source, caveat : str or None
        Where the law's symbols came from, and what they leave out (see :class:`LawSymbol`).
    models : dict of str to str
        Model label -> description of the plant (``"design model"`` for the design model).
    """

    frequencies: np.ndarray
    curves: dict
    computed: bool
    reason: str | None = None
    peaks: dict = field(default_factory=dict)
    radius_peaks: dict = field(default_factory=dict)
    domain: str | None = None
    grid: int = 0
    source: str | None = None
    caveat: str | None = None
    models: dict = field(default_factory=dict)

    @property
    def peak(self) -> dict:
        """Model label -> ``max_w sigma_max(M(w))`` (fine grid; the plotted curves' maximum if none)."""
        if self.peaks:
            return dict(self.peaks)
        return {label: float(np.max(values)) for label, values in self.curves.items()}

    @property
    def quantity(self) -> str:
        """The plotted quantity in words."""
        if self.domain == "input":
            return "sigma_max(Q (I - L P))" if self._mimo else "|Q (1 - L P)|"
        return "sigma_max(I - P L)" if self._mimo else "|1 - L P|"

    @property
    def _mimo(self) -> bool:
        return bool(self.radius_peaks) and self.radius_peaks != self.peaks

    def summary(self) -> dict:
        """Plain data for summary.json: ``computed``, ``reason``, ``peak`` (stable keys) and the certificate's details."""
        return {"computed": self.computed, "reason": self.reason, "peak": self.peak,
                "spectral_radius_peak": dict(self.radius_peaks), "quantity": self.quantity if self.computed else None,
                "domain": self.domain, "grid_frequencies": self.grid, "symbols": self.source, "caveat": self.caveat,
                "models": dict(self.models),
                "contraction": {label: bool(value < 1.0) for label, value in self.peak.items()}}


def _not_computed(reason: str) -> FrequencyView:
    return FrequencyView(np.zeros(0), {}, False, reason)


def frequency_view(law, problem, *, plants=(), covered=()) -> FrequencyView:
    """The frequency certificate of an LTI law on the design loop and on other loops, without lifted matrices.

    Parameters
    ----------
    law : LearningLaw
        A linear law (p_type, previous_feedback, q_filter, fir, gradient with a fixed step,
        norm_optimal, constrained (its unconstrained weights), model_inverse; others through their
        dense lifted matrices on short windows).
    problem : LearningProblem
        Design loop and trial length.
    plants : sequence of TwoDofLoop
        Drawn plants (``"drawn plant i"``), with the same law.
    covered : sequence of TwoDofLoop
        Covered plants of a plant set (``"covered plant i"``).

    Returns
    -------
    FrequencyView
        Curves ``sigma_max(M(w))`` and peaks on a grid of :func:`symbol_grid` frequencies; not
        computed (with the reason) for non-linear laws or loops and laws without an LTI symbol.
        O(n + F) memory for an n-sample window and F frequencies: no N x N matrix.
    """
    from optilc.simulation.problem import LearningProblem

    if (getattr(law, "nonlinear", False) or getattr(law, "energy_certificate", False) or problem.loop.nonlinear
            or not getattr(law, "linear", True)):
        return _not_computed("the law or the loop is not linear")
    delay = law.init(problem).delay
    design = problem.lifted(delay)
    length = symbol_grid(design.samples)
    frequencies = 2 * np.pi * np.arange(length // 2 + 1) / length
    design_symbol = plant_symbol(design, length)
    symbol = law_symbol(law, problem, frequencies, design_symbol)
    if isinstance(symbol, str):
        return _not_computed(symbol)
    loops = ([("design model", "design model", None)]
             + [(f"covered plant {i + 1}", loop.plant.description, loop) for i, loop in enumerate(covered)]
             + [(f"drawn plant {i + 1}", loop.plant.description, loop) for i, loop in enumerate(plants)])
    step = (length // 2) // POINTS
    curves, peaks, radii, models = {}, {}, {}, {}
    for label, description, loop in loops:
        plant = design_symbol if loop is None else plant_symbol(
            LearningProblem(loop=loop, samples=problem.samples).lifted(delay), length)
        sigma, rho = _extreme_values(iteration_symbol(symbol, plant))
        curves[label] = sigma[::step].copy()
        peaks[label], radii[label] = float(np.max(sigma)), float(np.max(rho))
        models[label] = description
    return FrequencyView(frequencies[::step].copy(), curves, True, None, peaks=peaks, radius_peaks=radii,
                         domain=symbol.domain, grid=frequencies.size, source=symbol.source, caveat=symbol.caveat,
                         models=models)


def law_symbol(law, problem, frequencies: np.ndarray, design_symbol: np.ndarray):
    """The :class:`LawSymbol` of a linear law on ``frequencies`` (rad/sample), or the reason there is none.

    Parameters
    ----------
    law : LearningLaw
    problem : LearningProblem
    frequencies : (F,) ndarray
    design_symbol : (F, ny, nu) complex ndarray
        ``P_d(e^jw)`` of the design model on the same frequencies (gradient and norm-optimal laws
        are built from it).
    """
    name = getattr(law, "name", "")
    ny, nu = design_symbol.shape[1:]
    F = frequencies.size
    eye = np.eye(nu)[None]

    def constant(gain):
        from optilc.laws.base import as_gain

        return np.broadcast_to(as_gain(gain, nu=nu, ny=ny, path="learning"), (F, nu, ny)).astype(complex)

    if name == "p_type":
        return LawSymbol(constant(law.eta), None)
    if name == "previous_feedback":
        workspace = law.init(problem)
        offset = workspace.data["shift"] - workspace.delay
        controller = problem.feedback_markov(workspace.window + abs(offset) + 1)  # (count, nu, ny)
        # A[t, c] = gain k_{offset + t - c}: L(w) = gain sum_j k_j e^{-jw (j - offset)} = gain e^{jw offset} K(e^jw),
        # K truncated to the taps the window's lifted A holds.
        response = _dtft(controller, frequencies) * np.exp(1j * frequencies * offset)[:, None, None]
        return LawSymbol(law.gain * response, None)
    if name == "q_filter":
        gp, gd = (constant(g) for g in (law.gp, law.gd))
        learning = gp + gd - np.exp(-1j * frequencies)[:, None, None] * gd
        q = _zero_phase(law.q, frequencies)[:, None, None] * eye
        return LawSymbol(q @ learning, q)
    if name == "fir":
        from optilc.analysis.lifted_iteration import q_filter_magnitude

        learning = law.frequency_response(frequencies)[:, None, None]
        if law.q is None:
            return LawSymbol(learning, None)
        q = np.asarray(q_filter_magnitude(law, frequencies), dtype=complex)[:, None, None]
        return LawSymbol(q * learning, q)
    if name == "gradient":
        return LawSymbol(law.fixed_beta * np.conj(np.transpose(design_symbol, (0, 2, 1))), None)
    if name in ("norm_optimal", "constrained"):
        weights = law.unconstrained if name == "constrained" else law
        return _norm_optimal_symbol(weights, design_symbol, name)
    if hasattr(law, "frequency_response") and (ny, nu) == (1, 1):
        learning = np.asarray(law.frequency_response(frequencies), dtype=complex).reshape(F, 1, 1)
        q = getattr(law, "q_response", None)
        if q is None or getattr(law, "q", None) is None:
            return LawSymbol(learning, None)
        q = np.asarray(q(frequencies), dtype=complex).reshape(F, 1, 1)
        return LawSymbol(q * learning, q)
    return _lifted_symbol(law, problem, frequencies)


def _norm_optimal_symbol(weights, P: np.ndarray, name: str) -> LawSymbol:
    qe, s, r = float(weights.qe), float(weights.s), float(weights.r)
    nu = P.shape[2]
    PH = np.conj(np.transpose(P, (0, 2, 1)))
    moving = qe * (PH @ P) + s * np.eye(nu)[None]  # W = qe P^H P + s I
    total = moving + r * np.eye(nu)[None]
    caveat = (f"{name}: the symbol of the interior of the trial; the lifted (H'H + s I)^-1 H' is not Toeplitz near "
              "the trial's ends")
    if name == "constrained":
        caveat += "; the unconstrained update with the same weights (input bounds are not covered)"
    ql = np.linalg.solve(total, qe * PH)
    # r = 0: no Q (the dense certificate's error iteration I - H A, A = W^-1 qe H'); else Q = (W + r I)^-1 W.
    return LawSymbol(ql, None if r == 0.0 else np.linalg.solve(total, moving), caveat=caveat)


def _dtft(blocks: np.ndarray, frequencies: np.ndarray) -> np.ndarray:
    """``sum_k b_k e^{-jwk}`` of (K, p, q) blocks at F frequencies (an FFT on the uniform grid of an rfft)."""
    length = 2 * (frequencies.size - 1)
    if length >= blocks.shape[0] and np.allclose(frequencies, 2 * np.pi * np.arange(frequencies.size) / length):
        return np.fft.rfft(blocks, n=length, axis=0)
    out = np.zeros((frequencies.size,) + blocks.shape[1:], dtype=complex)
    flat = blocks.reshape(blocks.shape[0], -1)
    k = np.arange(blocks.shape[0])
    for start in range(0, frequencies.size, 256):
        w = frequencies[start:start + 256]
        out[start:start + 256] = (np.exp(-1j * np.outer(w, k)) @ flat).reshape((w.size,) + blocks.shape[1:])
    return out


def _zero_phase(q, frequencies: np.ndarray) -> np.ndarray:
    """``|T(e^jw)|^2`` of a zero-phase Butterworth (backward then forward)."""
    from scipy.signal import freqz

    b, a = q.coefficients
    return np.abs(freqz(b, a, worN=frequencies)[1]) ** 2


def _lifted_symbol(law, problem, frequencies: np.ndarray):
    """The symbol read from the middle rows of the dense lifted matrices (short SISO windows), or the reason."""
    from optilc.analysis.lifted_iteration import expand_gain
    from optilc.models.lifted import is_long

    if problem.ny != 1 or problem.loop.learned_channels != 1:
        return f"{law.name} has no symbol of its own and its lifted matrices are read for SISO laws only"
    if is_long(problem.lifted(law.init(problem).delay)):
        return (f"the trial is long and {law.name} has no symbol of its own: its lifted matrix is not formed "
                "(DESIGN.md numerical rules)")
    linear = law.linear_model(problem)
    lifted = linear.lifted
    A = expand_gain(linear.A, rows=lifted.H.shape[1], cols=lifted.H.shape[0], block=(1, 1))
    learning = _symbol(A, frequencies)
    if learning is None:
        return f"{law.name}'s lifted learning matrix is not Toeplitz (not one filter for every sample)"
    if linear.Q is None:
        return LawSymbol(learning[:, None, None], None, source="lifted matrix (middle row)")
    q_filter = _symbol(linear.Q, frequencies)
    if q_filter is None:
        return f"{law.name}'s Q-filter matrix is not Toeplitz"
    return LawSymbol((q_filter * learning)[:, None, None], q_filter[:, None, None], source="lifted matrix (middle row)")


def _symbol(matrix: np.ndarray, frequencies: np.ndarray):
    """The frequency response of a Toeplitz matrix from its middle row, or None when not Toeplitz.

    Row i of a Toeplitz ``M`` holds ``m_{i-c}`` at column c; ``sum_j m_j e^{-jwj}`` is its symbol.
    Toeplitz to 1e-9 of the largest entry, away from the first and last quarter (where a
    zero-phase filter's reflection at the trial's ends may differ).
    """
    M = np.asarray(matrix, dtype=float)
    n = M.shape[0]
    scale = max(float(np.max(np.abs(M))), 1e-300)
    inner = slice(n // 4, n - n // 4)
    if n < 4 or not np.allclose(M[inner, inner][1:, 1:], M[inner, inner][:-1, :-1], atol=1e-9 * scale):
        return None
    middle = n // 2
    lags = middle - np.arange(n)  # column c holds m_{middle - c}
    out = np.zeros(frequencies.size, dtype=complex)
    for start in range(0, frequencies.size, 256):
        w = frequencies[start:start + 256]
        out[start:start + 256] = np.exp(-1j * np.outer(w, lags)) @ M[middle]
    return out


def q_product_bound(law, problem, *, plant=None) -> float:
    """``sup_w |Q(e^jw)| * sup_w |1 - L(e^jw) P(e^jw)|``: an upper bound of ``||Q (I - A H)||_2`` on every window.

    For a SISO ``q_filter`` law, or a causal ``fir`` law with a Q-filter, on a plant whose window H is lower
    triangular: ``I - A H`` is then the Toeplitz section of ``1 - L P`` (products of lower-triangular
    Toeplitz sections are sections of the product) and ``Q = T T'`` has ``||Q||_2 = ||T||_2^2 <= sup |T|^2``;
    both suprema are sampled on the certificate's FFT grid. NaN for every other law or plant.
    """
    name = getattr(law, "name", "")
    if name not in ("q_filter", "fir") or getattr(law, "q", None) is None or (problem.ny, problem.nu) != (1, 1):
        return float("nan")
    if name == "fir" and law.taps_before != 0:
        return float("nan")
    delay = problem.relative_degree if law.delay is None else law.delay
    lifted = problem.lifted(delay) if plant is None else plant
    if lifted.delay > lifted.relative_degree:
        return float("nan")
    length = symbol_grid(lifted.samples)
    frequencies = 2 * np.pi * np.arange(length // 2 + 1) / length
    P = plant_symbol(lifted, length)[:, 0, 0]
    if name == "q_filter":
        gp, gd = float(np.squeeze(law.gp)), float(np.squeeze(law.gd))
        learning = gp + gd - gd * np.exp(-1j * frequencies)
    else:
        learning = law.frequency_response(frequencies)
    return float(np.max(_zero_phase(law.q, frequencies)) * np.max(np.abs(1.0 - learning * P)))
