"""Report section and summary.json entries of comparison mode (``compare:``, :mod:`optilc.studies.comparison`)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["comparison_section", "schemes_summary"]


def _certificate_entry(certificate) -> dict:
    """The DESIGN.md certificate keys of one scheme (lifted, or local Jacobian for Newton ILC)."""
    return {"spectral_radius": _finite(certificate.spectral_radius),
            "max_singular_value": _finite(certificate.max_singular_value),
            "robust": certificate.robust, "plants": certificate.plants,
            "method": certificate.convergence.method, "statement": certificate.statement}


def _finite(value):
    return float(value) if value is not None and math.isfinite(value) else None


def schemes_summary(schemes) -> dict:
    """summary.json ``schemes``: law name -> {design, verification} (DESIGN.md keys per scheme)."""
    out = {}
    for scheme in schemes:
        h = scheme.history
        out[scheme.name] = {
            "design": {"law": scheme.name, "path": scheme.path, **scheme.law.parameters(),
                       "certificate": _certificate_entry(scheme.certificate)},
            "verification": {"trials": len(h.trials) - 1, "error_norm": h.error_norm, "error_rms": h.error_rms,
                             "error_max": h.error_max, "feedback_norm": h.feedback_norm},
        }
    return out


def comparison_section(schemes, figures, section) -> dict:
    """The "Comparison of learning laws" section: overlaid error norms and a table per law."""
    from optilc.studies.comparison import trials_to_reach

    rows = []
    for scheme in schemes:
        h, c = scheme.history, _certificate_entry(scheme.certificate)
        rho, sigma = c["spectral_radius"], c["max_singular_value"]
        reach = trials_to_reach(h.error_norm, 1e-2)
        rows.append([scheme.name, scheme.path, c["method"],
                     "—" if rho is None else f"{rho:.4g}", "—" if sigma is None else f"{sigma:.4g}",
                     f"{h.error_norm[0]:.4g}", f"{h.error_norm[-1]:.4g}",
                     "not reached" if reach is None else str(reach)])
    statements = [f"{scheme.name}: {_certificate_entry(scheme.certificate)['statement']}" for scheme in schemes]
    curves = {scheme.name: np.asarray(scheme.history.error_norm) for scheme in schemes}
    return section(
        "comparison", "Comparison of learning laws",
        paragraphs=["The laws below ran on the same design loop, task and disturbances, for the same number of "
                    "trials (trial 0 is the same for all: no learning yet). Each has its own certificate: the "
                    "lifted linear certificate for linear laws, a local Jacobian analysis for Newton ILC.",
                    *statements],
        tables=[{"caption": "Laws compared", "columns": ["law", "spec key", "certificate", "spectral radius",
                                                        "max singular value", "error 2-norm, trial 0",
                                                        "error 2-norm, last trial", "trials to 1 % of trial 0"],
                 "rows": rows}],
        figures=[{"title": "Error 2-norm per trial, every law (design model)", "svg": figures.error_norm_figure(curves),
                  "caption": "One curve per law, logarithmic axis."}])
