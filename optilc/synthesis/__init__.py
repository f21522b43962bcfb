"""Convex programs (cvxpy/OSQP) that synthesise learning laws.

Names are re-exported lazily (PEP 562), so importing one synthesis module does not import the
solvers of the others (DESIGN.md, start-up). The constrained least squares that parameterised laws
solve every trial (``ConstrainedLeastSquares``, ``FitBounds``, ``FitResult``) live with the laws, in
:mod:`optilc.laws.least_squares`.
"""

_EXPORTS = {
    "ConstrainedLeastSquares": "optilc.laws.least_squares",
    "FitBounds": "optilc.laws.least_squares",
    "FitResult": "optilc.laws.least_squares",
    "RobustCertificate": "robust",
    "RobustGain": "robust",
    "SampledWorstCase": "robust",
    "TargetGain": "robust",
    "design_target": "robust",
    "eta_from_target": "robust",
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
