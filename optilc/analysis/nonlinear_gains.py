"""[SA] 5.4.2 gain bounds of a non-linear loop along the trajectories its trials visited."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from optilc.analysis.lifted_iteration import EtaRange
from optilc.errors import SpecError
from optilc.simulation.loop import TrialRecord, TwoDofLoop
from optilc.simulation.trial_map import TrialMap, _learned, structural_delay

__all__ = ['GainBounds', 'gain_bounds']


@dataclass(frozen=True)
class GainBounds:
    """Instantaneous gains ``g(t) = d y(t+m)/d u_ff(t)`` along visited trajectories, and their bounds.

    Attributes
    ----------
    gains : (trials, n, ny, nu) ndarray
        ``g(t)`` for t = 0 .. n-1 (``n = N - m``) along each evaluated trial.
    delay : int
        ``m``, the structural delay (or the one given).
    g_low, g_high : float or None
        SISO: ``min_t g(t)`` and ``max_t g(t)`` over all evaluated trials; None for MIMO.
    singular_value_range : (float, float)
        Smallest and largest singular value of ``g(t)`` over all samples and trials.
    eigenvalue_real_range : (float, float) or None
        Square MIMO (and SISO): smallest and largest real part of the eigenvalues of ``g(t)``.
    sign_definite : bool
        SISO: ``g(t)`` never changes sign and never vanishes. Square MIMO: every eigenvalue
        of every ``g(t)`` has real part of one strict sign.
    eta_range : EtaRange
        SISO: gains with ``0 < eta g(t) < 2`` for every evaluated t: ``(0, 2/g_h)`` when
        ``g_l > 0``, ``(2/g_l, 0)`` when ``g_h < 0``; NaN ends when the gain is not
        sign-definite, and for MIMO (where [SA] uses an approximate inverse, 5.32-5.36).
    trials : int
        How many trajectories were evaluated.
    statement : str
        What the bounds show, and what they do not.
    """

    gains: np.ndarray
    delay: int
    g_low: float | None
    g_high: float | None
    singular_value_range: tuple[float, float]
    eigenvalue_real_range: tuple[float, float] | None
    sign_definite: bool
    eta_range: EtaRange
    trials: int
    statement: str

    @property
    def admissible(self) -> bool:
        """True when a P-type gain satisfies the sampled SISO condition."""
        return not self.eta_range.empty


def _trajectories(trials, *, loop: TwoDofLoop, reference, output_disturbance, input_disturbance):
    """[(TrialMap, u_ff)] for each trial given as a History, TrialRecords or input arrays.

    A TrialRecord's measurement noise is recovered as ``e - e_measured`` so the re-traced
    trajectory is the one the trial visited (on ``loop``).
    """
    if hasattr(trials, "trials") and hasattr(trials, "reference"):  # a History
        records = list(trials.trials)
    elif isinstance(trials, (TrialRecord, np.ndarray)):
        records = [trials]
    elif isinstance(trials, Sequence) and trials:
        records = list(trials)
    else:
        raise SpecError(f"expected a History, a TrialRecord, an (N, nu) input array or a non-empty sequence "
                        f"of them, got {type(trials).__name__}")
    maps = {}
    out = []
    for record in records:
        if isinstance(record, TrialRecord):
            u_ff, noise = record.u_ff, record.e - record.e_measured
            key = noise.tobytes() if np.any(noise) else None
        else:
            u_ff, noise, key = record, None, None
        if key not in maps:
            maps[key] = TrialMap(loop=loop, reference=reference, output_disturbance=output_disturbance,
                                 input_disturbance=input_disturbance, noise=noise)
        out.append((maps[key], u_ff))
    return out


def gain_bounds(loop: TwoDofLoop, trials, *, reference: np.ndarray,
                output_disturbance: np.ndarray | None = None, input_disturbance: np.ndarray | None = None,
                delay: int | None = None, warn: bool = True) -> GainBounds:
    """Bounds ``g_l <= g(t) <= g_h`` of the instantaneous gain along visited trajectories (5.4.2).

    [SA] 5.4.2: for a causal SISO map whose instantaneous gain ``dH_d/du`` is sign-definite and
    bounded, ``0 < g_l <= g(t) <= g_h``, P-type learning ``u(t) <- u(t) + eta e(t+m)``
    converges for ``0 < eta < 2 / g_h``. Here ``g(t) = d y(t+m) / d u_ff(t)`` is computed exactly
    (CasADi AD of ``m`` loop steps, mapped over the trial: one compiled call per trajectory,
    no ``N x N`` matrix) along each given trajectory.

    Parameters
    ----------
    loop : TwoDofLoop
        The loop whose gains are wanted (the design loop, or the actual one the trials ran on).
    trials : History, TrialRecord, (N, nu) ndarray, or a sequence of them
        Trajectories to evaluate along: each record's ``u_ff`` and its measurement noise
        (``e - e_measured``) are replayed on ``loop``; arrays are feed-forward inputs.
    reference : (N, ny) ndarray
    output_disturbance : (N, ny) ndarray, optional
    input_disturbance : (N, nu) ndarray, optional
        Repetitive disturbances of the trials.
    delay : int, optional
        ``m``; default :func:`structural_delay`.
    warn : bool
        Emit a ``UserWarning`` when the gain is not sign-definite (default True).

    Returns
    -------
    GainBounds

    Warns
    -----
    UserWarning
        When ``g(t)`` changes sign or vanishes along the trajectories: no P-type gain is
        admissible by this condition.

    Notes
    -----
    The bounds are *sampled* along the trajectories evaluated, not proven for every input the
    learning may produce; later trials may visit states with gains outside ``[g_l, g_h]``.
    The condition also ignores the off-diagonal part of ``J``: for an LTI loop
    (``g(t) = h_m``) it is exactly the eigenvalue condition ``rho(I - eta H) < 1``, which says
    nothing about transient growth (ILC-NOTES section 4).
    """
    m = structural_delay(loop) if delay is None else int(delay)
    pairs = _trajectories(trials, loop=loop, reference=reference, output_disturbance=output_disturbance,
                          input_disturbance=input_disturbance)
    gains = np.stack([trial_map.gains(u_ff, m) for trial_map, u_ff in pairs])
    nl = _learned(loop)
    flat = gains.reshape(-1, loop.ny, nl)
    singular = np.linalg.svd(flat, compute_uv=False)
    sigma = (float(singular.min()), float(singular.max()))
    square = loop.ny == nl
    real = None
    if square:
        eig = np.linalg.eigvals(flat).real
        real = (float(eig.min()), float(eig.max()))
    siso = loop.ny == 1 and nl == 1
    g_low = float(flat.min()) if siso else None
    g_high = float(flat.max()) if siso else None
    sign_definite = bool(square and (real[0] > 0 or real[1] < 0))
    where = (f"along {len(pairs)} trajectory(ies) of {flat.shape[0] // len(pairs)} samples each "
             f"(delay m = {m})")
    if siso and sign_definite:
        eta = EtaRange(0.0, 2.0 / g_high) if g_low > 0 else EtaRange(2.0 / g_low, 0.0)
        statement = (f"The instantaneous gain g(t) = dy(t+{m})/du_ff(t) stays in [{g_low:.6g}, {g_high:.6g}] "
                     f"{where}: it is sign-definite, so the SISO condition of [SA] 5.4.2 admits P-type gains "
                     f"{eta.low:.6g} < eta < {eta.high:.6g}. These bounds are sampled along the evaluated "
                     "trajectories only, not proven for every input the learning may visit; later trials can "
                     "meet gains outside them. The condition ignores J's off-diagonal part (for an LTI loop it "
                     "is the eigenvalue condition rho(I - eta H) < 1, not a bound on transient growth).")
    elif siso:
        eta = EtaRange(math.nan, math.nan)
        what = "changes sign" if g_low < 0 < g_high else "vanishes"
        statement = (f"The instantaneous gain g(t) = dy(t+{m})/du_ff(t) {what} {where} (range "
                     f"[{g_low:.6g}, {g_high:.6g}]): it is not sign-definite, so no P-type gain is admissible "
                     "by the condition of [SA] 5.4.2; learning with a fixed eta may diverge where the sign "
                     "flips. Consider Newton ILC (its step uses the local Jacobian) or another operating range.")
    else:
        eta = EtaRange(math.nan, math.nan)
        shape = f"{loop.ny} x {nl}"
        statement = (f"MIMO loop: the {shape} gain blocks g(t) {where} have singular values in "
                     f"[{sigma[0]:.6g}, {sigma[1]:.6g}]"
                     + (f" and eigenvalue real parts in [{real[0]:.6g}, {real[1]:.6g}]" if square else "")
                     + ". The scalar P-type condition does not apply; [SA] 5.32-5.36 use an approximate inverse "
                     "gain with bounded relative error (Newton ILC uses the exact one). Sampled along the "
                     "evaluated trajectories only.")
    if warn and not sign_definite and square:
        warnings.warn(f"instantaneous gain not sign-definite: {statement}", UserWarning, stacklevel=2)
    return GainBounds(gains=gains, delay=m, g_low=g_low, g_high=g_high, singular_value_range=sigma,
                      eigenvalue_real_range=real, sign_definite=sign_definite, eta_range=eta,
                      trials=len(pairs), statement=statement)
