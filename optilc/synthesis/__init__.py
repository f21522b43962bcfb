"""Convex programs (cvxpy/OSQP) that synthesise learning laws.

Names are re-exported lazily (PEP 562), so importing one synthesis module does not import the
solvers of the others (DESIGN.md, start-up). The constrained least squares that parameterised laws
solve every trial (``ConstrainedLeastSquares``, ``FitBounds``, ``FitResult``) live with the laws, in
:mod:`optilc.laws.least_squares` and :mod:`optilc.laws.fit_bounds`.
"""

_EXPORTS = {
    "ConstrainedLeastSquares": "optilc.laws.least_squares",
    "FitBounds": "optilc.laws.fit_bounds",
    "FitResult": "optilc.laws.least_squares",
    "RobustCertificate": "robust_certificates",
    "RobustGain": "robust_certificates",
    "SampledWorstCase": "robust_certificates",
    "TargetGain": "robust_certificates",
    "design_target": "target_dynamics",
    "eta_from_target": "target_dynamics",
    "robust_eta": "robust",
    "LiftedDesign": "lifted",
    "lifted_matrix": "lifted",
    "FirDesign": "fir",
    "fir_filter": "fir",
    "plant_frequency_response": "fir",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        from importlib import import_module

        module = _EXPORTS[name]
        return getattr(import_module(module if module.startswith("optilc.") else f"{__name__}.{module}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
