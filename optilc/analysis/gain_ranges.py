"""The admissible scalar gains of a certificate: computed only for laws that have a scalar gain.

The certificate reports, beside the law's own iteration, the open intervals of scalar gains
``A = eta I`` with ``rho(I - eta H) < 1`` (asymptotic) and ``||I - eta H||_2 < 1`` (monotone)
on the lifted design model (:func:`optilc.analysis.lifted_iteration.eta_range`). They answer
"how far can eta move?" and mean something only for a law whose gain *is* such an eta: the
P-type law with a scalar ``eta`` (ILC-NOTES (5.7), (5.19)-(5.21)), also as the target of a
parameterised feed-forward. For every other law (norm-optimal, FIR, Q-filter, a matrix gain,
a full lifted A, previous feedback, Newton, the robot laws) they are not computed, and
:attr:`GainRanges.not_computed` says why; summary.json keeps the keys ``eta_range_asymptotic``
and ``eta_range_monotone`` as null and gives that reason as ``eta_range_not_computed``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.analysis.blas_threads import blas_threads
from optilc.analysis.lifted_iteration import EtaRange, _asymptotic_range, block_triangular_eigenvalues, eta_range
from optilc.models import lifted as lifted_model  # DENSE_LIMIT read at call time (tests lower it)
from optilc.models.lifted import LiftedSystem, is_long

__all__ = ["GainRanges", "NOT_COMPUTED", "gain_sweep", "scalar_gain_ranges", "scalar_gain_reason"]

#: Why a law without a scalar gain gets no eta ranges, by law name.
NOT_COMPUTED = {
    "norm_optimal": "norm-optimal learning has no scalar gain: its update is fixed by the weights qe, s and r",
    "constrained": "constrained norm-optimal learning has no scalar gain: its update is fixed by the weights "
                   "qe, s and r and the bounds",
    "fir": "the FIR law's gain is its tap vector l_j, not a scalar eta",
    "q_filter": "the Q-filtered law's iteration is Q (I - A H) with its PD gains, not I - eta H",
    "lifted": "the law's gain is a full lifted matrix A, not a scalar eta",
    "previous_feedback": "the law learns the feedback input (A = g K, through the controller), not a scalar eta "
                         "times the error",
    "newton": "Newton ILC has no scalar gain eta: its step is beta J^-1 e with the trial Jacobian J",
}


@dataclass(frozen=True)
class GainRanges:
    """Admissible scalar gains ``A = eta I`` on the lifted design model, or why they were not computed.

    Attributes
    ----------
    asymptotic, monotone : EtaRange or None
        Open intervals with ``rho(I - eta H) < 1`` and ``||I - eta H||_2 < 1``; an
        :class:`EtaRange` of NaNs when no gain satisfies the criterion, None when not computed.
    not_computed : str or None
        Why a None range was not computed (None when both were).
    """

    asymptotic: EtaRange | None
    monotone: EtaRange | None
    not_computed: str | None = None


def scalar_gain_reason(law) -> str | None:
    """None when ``law`` has a scalar gain eta to range, else one sentence saying why it has none.

    Parameters
    ----------
    law : LearningLaw
        A law of :mod:`optilc.laws`; a parameterised law is judged by its target law.

    Returns
    -------
    str or None
    """
    name = getattr(law, "name", "")
    if name == "parameterised":
        inner = scalar_gain_reason(law.target)
        return None if inner is None else f"the parameterised law's target: {inner}"
    if name == "p_type":
        shape = np.shape(law.eta)
        if len(shape) == 0:
            return None
        return (f"the law's gain eta is a {' x '.join(str(n) for n in shape)} matrix, not a scalar; the ranges "
                "of A = eta I would be those of another law")
    return NOT_COMPUTED.get(name, f"the {name or 'given'} law has no scalar gain eta (A = eta I) to range")


def scalar_gain_ranges(law, lifted: LiftedSystem) -> GainRanges:
    """The eta ranges of a law's certificate (ILC-NOTES section 4), only where the law has a scalar eta.

    Parameters
    ----------
    law : LearningLaw
    lifted : LiftedSystem
        Lifted design model for the law's assumed delay, ``(N*ny, N*nu)``.

    Returns
    -------
    GainRanges
        Both ranges for a scalar P-type gain on a square model with a dense window. A window
        above ``DENSE_LIMIT`` gets the asymptotic range only (from the eigenvalues of ``h_d``,
        exact for the triangular H of the true delay): the monotone one needs the dense H.
    """
    reason = scalar_gain_reason(law)
    if reason is None and lifted.ny != lifted.nu:
        reason = f"the design model is not square ({lifted.ny} outputs, {lifted.nu} inputs): A = eta I needs ny = nu"
    if reason is not None:
        return GainRanges(None, None, reason)
    if is_long(lifted):
        return GainRanges(_asymptotic_range(np.linalg.eigvals(lifted.first_markov)), None,
                          f"eta_range_monotone: the {lifted.samples}-sample window is beyond the dense limit of "
                          f"{lifted_model.DENSE_LIMIT}; ||I - eta H||_2 needs the dense lifted H")
    return GainRanges(eta_range(lifted), eta_range(lifted, criterion="singular_value"))


def gain_sweep(lifted: LiftedSystem, gains) -> tuple[np.ndarray, np.ndarray]:
    """Spectral radius and largest singular value of ``I - eta H`` over scalar gains (a figure's data).

    Parameters
    ----------
    lifted : LiftedSystem
        Square lifted design model, ``(N*ny, N*ny)``, at most ``DENSE_LIMIT`` rows.
    gains : (G,) array_like
        The scalar gains eta.

    Returns
    -------
    rho, sigma : (G,) ndarray
        ``rho(I - eta H)`` (eigenvalues read from the diagonal blocks when H is block
        triangular) and ``||I - eta H||_2``, one dense SVD per gain, with one BLAS thread
        (:func:`optilc.analysis.blas_threads.blas_threads`).
    """
    identity = np.eye(lifted.H.shape[0])
    rho, sigma = [], []
    with blas_threads(lifted.H.shape[0]):
        for gain in np.asarray(gains, dtype=float):
            M = identity - gain * lifted.H
            rho.append(float(np.max(np.abs(block_triangular_eigenvalues(M, lifted.ny)))))
            sigma.append(float(np.linalg.norm(M, 2)))
    return np.array(rho), np.array(sigma)
