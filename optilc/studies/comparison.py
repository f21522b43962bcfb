"""Comparison mode: several learning laws on the same loop, task and trials (``compare:``).

A spec's ``learning`` section is the primary law; each entry of ``compare`` is another learning
section, built (or synthesised) on the same design loop and run for the same trials with the
same disturbances. Each law gets its own certificate: the lifted linear certificate
(:func:`optilc.analysis.certify`) for the linear laws, the local Jacobian certificate
(:func:`optilc.analysis.newton.newton_certificate`) for Newton ILC. The report overlays the per-trial
error norms of every scheme; summary.json holds them under ``schemes``, keyed by law name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Scheme", "compare_laws", "trials_to_reach"]


@dataclass(frozen=True)
class Scheme:
    """One learning law of a comparison, with its certificate and its trials.

    Attributes
    ----------
    name : str
        The spec's law name (``p_type``, ``newton``, ...), the key in summary.json ``schemes``.
    path : str
        Key path of its learning section (``learning`` or ``compare[i]``).
    law : LearningLaw
    certificate : Certificate
        What was proven for this law on the design model (see the module docstring).
    history : History
        Its trials on the design loop.
    synthesis : object or None
        The synthesis result, for synthesised laws.
    """

    name: str
    path: str
    law: object
    certificate: object
    history: object
    synthesis: object | None = None


def compare_laws(built, *, primary_certificate, primary_history, progress=lambda message: None) -> tuple[Scheme, ...]:
    """Run every law of ``spec.compare`` on the design loop, after the primary law.

    Parameters
    ----------
    built : Design
        The built design (:func:`optilc.design.build`); its ``law`` is the primary law.
    primary_certificate, primary_history
        The primary law's certificate and design-model trials (already computed by the caller).
    progress : callable
        Receives one line per scheme.

    Returns
    -------
    tuple of Scheme
        The primary law first, then the ``compare`` entries in order.
    """
    from optilc.analysis.certificate import certify
    from optilc.design.builder import compared_laws

    spec = built.spec
    schemes = [Scheme(name=spec.learning.law, path="learning", law=built.law, certificate=primary_certificate,
                      history=primary_history, synthesis=built.synthesis)]
    for path, learning, law, synthesis in compared_laws(built):
        certificate = certify(law, built.problem())
        history = built.run(law)
        progress(f"compare {learning.law}: error 2-norm {history.error_norm[0]:.4g} -> "
                 f"{history.error_norm[-1]:.4g} over {built.trials} trials")
        schemes.append(Scheme(name=learning.law, path=path, law=law, certificate=certificate, history=history,
                              synthesis=synthesis))
    return tuple(schemes)


def trials_to_reach(error_norm: np.ndarray, fraction: float) -> int | None:
    """First trial whose error 2-norm is at most ``fraction`` of trial 0's (None if never)."""
    below = np.flatnonzero(np.asarray(error_norm) <= fraction * error_norm[0])
    return int(below[0]) if below.size else None
