"""Convex programs (cvxpy/OSQP) that synthesise learning laws.

Names are re-exported lazily (PEP 562), so importing one synthesis module does not import the
solvers of the others (DESIGN.md, start-up).
"""

_EXPORTS = {
    "ConstrainedLeastSquares": "least_squares",
    "FitBounds": "least_squares",
    "FitResult": "least_squares",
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

        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
