"""The certificate section of a design report: what was proven, on which model, from what it was
computed, and what was not computed (and why)."""

from __future__ import annotations

import numpy as np

from optilc.report.design_sections import _finite, _short_matrix
from optilc.report.sections import section as _section

__all__ = ["certificate_section"]


def _energy_certificate_section(design, certificate) -> dict:
    """A robot law's certificate: its argument and assumptions; nothing lifted is computed."""
    law = design.law
    rows = [["argument", law.argument or "none for this law", None],
            *[["assumption", text, None] for text in law.assumptions],
            ["spectral radius, singular values, Markov blocks", "not computed", "no lifted model of the arm under "
                                                                               "PD feedback"],
            ["plants covered", certificate.plants, "the design arm only" if certificate.robust is None
             else "the set's arms are verified by trials, not covered"]]
    return _section("certificate", "Certificate", paragraphs=[certificate.statement],
                    notes=["Whether V^j decreased in the simulated trials is in the section Trial energy V^j."],
                    tables=[{"caption": "The convergence argument of the law", "columns": ["item", "value", "note"],
                             "rows": rows}])


def certificate_section(design, certificate, figures, *, frequency=None) -> dict:
    c = certificate.convergence
    if c.domain == "energy":
        return _energy_certificate_section(design, certificate)
    nominal = certificate.nominal or c
    rows = [
        ["spectral radius rho(M), design model" + (" (bound: ||M||_2)" if nominal.spectral_radius_is_bound else ""),
         _finite(nominal.spectral_radius), "asymptotic convergence" if nominal.asymptotic else
         ("not proven" if not np.isfinite(nominal.spectral_radius) else "NOT convergent")],
        ["max singular value ||M||_2, design model", nominal.max_singular_value,
         "monotone" if nominal.monotone else "not proven monotone"],
        ["transient peak max_k ||M^k||_2 (k <= 200), design model", _finite(nominal.transient_peak), None],
    ]
    if nominal.method == "Lanczos (FFT products)":
        rows += [["||M||_2 method, design model", f"Lanczos on the operator (FFT products, {nominal.products} products)",
                  f"relative accuracy {nominal.norm_tolerance:.1g}; no lifted matrix formed"],
                 ["eigenvalues, design model", nominal.eigenvalue_method, None]]
    if np.isfinite(getattr(nominal, "frequency_bound", float("nan"))):
        rows.append(["frequency certificate max_w sigma_max(M(e^jw)), design model", nominal.frequency_bound,
                     ("an upper bound of ||M||_2 (Toeplitz section)" if nominal.frequency_bounds_norm else
                      "the infinite-trial rate (not a bound of this window's ||M||_2)")])
    if certificate.per_plant:
        rows += [[f"spectral radius, worst of the plant set ({certificate.plants} plants)", _finite(c.spectral_radius),
                  "asymptotic convergence on every covered plant" if c.asymptotic else
                  ("not proven on every plant" if not np.isfinite(c.spectral_radius) else
                   "NOT convergent on every plant")],
                 [f"max singular value, worst of the plant set ({certificate.plants} plants)", c.max_singular_value,
                  "monotone on every covered plant" if c.monotone else "not proven monotone on every plant"]]
    rows += [
        ["assumed delay d / relative degree m", f"{certificate.delay} / {certificate.relative_degree}", None],
        ["first Markov block h_d", _short_matrix(certificate.first_markov), None],
        *_eta_rows(certificate),
        ["deadbeat gain h_d^-1", *_deadbeat_cells(certificate)],
        ["condition number of H", _finite(certificate.condition_number),
         None if np.isfinite(certificate.condition_number) else "no dense lifted H (long trial or no lifted model)"],
        ["plants covered", certificate.plants, "design model only" if certificate.robust is None else None],
    ]
    figs = [] if c.eigenvalues.size == 0 else [{
        "title": "Eigenvalues of the iteration matrix (design model)", "svg": figures.eigenvalue_figure(c.eigenvalues),
        "caption": f"Eigenvalues of {'I - H A' if c.domain == 'error' else 'Q (I - A H)'} and the unit "
                   "circle: all inside proves asymptotic convergence."}]
    sweep = _gain_sweep(design, certificate)
    if sweep is not None:
        gains, curves, marks = sweep
        figs.append({"title": "Scalar gain sweep (design model)", "svg": figures.gain_sweep_figure(gains, curves, marks=marks),
                     "caption": "Spectral radius and largest singular value of I - eta H against a scalar "
                                "learning gain eta, for the assumed delay."})
    notes = []
    if nominal.asymptotic and not nominal.monotone:
        peak = f" (up to x{nominal.transient_peak:.4g})" if np.isfinite(nominal.transient_peak) else ""
        notes.append(f"On the design model rho < 1 but ||M||_2 = {nominal.max_singular_value:.4g} >= 1: the error "
                     f"may grow{peak} before it converges.")
    if certificate.delay != certificate.relative_degree:
        notes.append(f"The law assumes delay {certificate.delay} but the design model's relative degree is "
                     f"{certificate.relative_degree}.")
    paragraphs = [certificate.statement]
    if frequency is not None and frequency.computed:
        figs.append(_frequency_figure(frequency, figures, design.loop.dt))
        paragraphs.append(_frequency_paragraph(frequency))
    elif frequency is not None:
        paragraphs.append(f"Frequency certificate |Q (1 - L P)|: not computed ({frequency.reason}).")
    return _section("certificate", "Certificate", paragraphs=paragraphs, notes=notes,
                    tables=[{"caption": _certificate_caption(c),
                             "columns": ["quantity", "value", "verdict"], "rows": rows}],
                    figures=figs)


def _frequency_models(frequency) -> str:
    """The models of the frequency figure in words: the design model, covered and drawn plants."""
    labels = list(frequency.peak)
    covered = sum(label.startswith("covered") for label in labels)
    drawn = sum(label.startswith("drawn") for label in labels)
    parts = ["design model"] + ([f"{covered} covered plant{'s' if covered > 1 else ''}"] if covered else []) \
        + ([f"{drawn} drawn plant{'s' if drawn > 1 else ''}"] if drawn else [])
    return " and ".join([", ".join(parts[:-1]), parts[-1]]) if len(parts) > 1 else parts[0]


def _frequency_paragraph(frequency) -> str:
    """The frequency certificate's peaks per model, in words."""
    peaks = ", ".join(f"{label} {value:.4g}" for label, value in frequency.peak.items())
    text = (f"Frequency certificate max_w {frequency.quantity} from the law's symbols "
            f"({frequency.source}; {frequency.grid} frequencies on [0, pi]): {peaks}.")
    if frequency.caveat:
        text += f" Caveat: {frequency.caveat}."
    return text


def _frequency_figure(frequency, figures, dt: float) -> dict:
    """sigma_max(M(e^jw)) (SISO: |Q (1 - L P)|) against frequency for every model, with the bound 1."""
    peaks = frequency.peak
    worst = max(peaks, key=peaks.get)
    quantity = frequency.quantity
    return {"title": f"Frequency certificate {quantity} ({_frequency_models(frequency)})",
            "svg": figures.gain_sweep_figure(frequency.frequencies / (2 * np.pi * dt), frequency.curves,
                                             xlabel="frequency [Hz]", ylabel=f"{quantity} per trial"),
            "caption": f"The per-trial factor of each frequency of a long trial (ILC-NOTES sections 3-4 and 10), "
                       f"computed from the law's symbols without lifted matrices; below 1 everywhere for "
                       f"convergence of the infinite-length trial; largest {peaks[worst]:.4g} ({worst}, on the "
                       f"{frequency.grid}-point grid). The lifted numbers above are the finite-N certificate; "
                       "this is the frequency picture beside them (the Nyquist frequency is at the right end)."}


def _certificate_caption(c) -> str:
    """What the certificate table was computed from, in words."""
    if c.method == "frequency condition":
        return "Frequency condition of the design model (long trial: no lifted matrices were formed)"
    if c.method.startswith("local Jacobian"):
        return "Recomputed from the trial Jacobian of the design model (a local result)"
    if c.method == "frequency bound":
        return "Recomputed from the lifted design model (eigenvalues exact, ||M||_2 by its frequency bound)"
    if c.method == "Lanczos (FFT products)":
        return ("Recomputed from the design model's iteration operator (long trial: FFT products, ||M||_2 by "
                "Lanczos; no lifted matrix formed)")
    return "Recomputed from the lifted design model"


def _deadbeat_cells(certificate) -> list:
    """[value, why] of the deadbeat gain h_d^-1: the gain, or "not computed" and the reason."""
    if certificate.deadbeat_gain is not None:
        return [_short_matrix(certificate.deadbeat_gain), None]
    h = np.asarray(certificate.first_markov, dtype=float)
    if not np.all(np.isfinite(h)):
        return ["not computed", "no lifted model"]
    if h.shape[0] != h.shape[1]:
        return ["not computed", f"h_d is {h.shape[0]} x {h.shape[1]} (not square)"]
    if np.linalg.cond(h) > 1e12:
        return ["none", "h_d is singular"]
    return ["not computed", "not needed by this certificate (long trial)"]


def _gain_sweep(design, certificate):
    """rho and ||.||_2 of I - eta H over a range of scalar eta (scalar P-type laws only)."""
    from optilc.analysis.gain_ranges import gain_sweep
    from optilc.models.lifted import is_long
    from optilc.simulation.problem import LearningProblem

    if design.law.name != "p_type" or np.ndim(design.law.eta) != 0:
        return None
    lifted = LearningProblem(loop=design.loop, samples=design.t.size).lifted(certificate.delay)
    if lifted.ny != lifted.nu or is_long(lifted):
        return None
    eta = float(design.law.eta)
    deadbeat = certificate.deadbeat_gain if isinstance(certificate.deadbeat_gain, float) else 0.0
    span = max(abs(eta) * 2.5, abs(deadbeat) * 2.2)
    gains = np.linspace(0, span if eta > 0 else -span, 121)
    rho, sigma = gain_sweep(lifted, gains)  # one BLAS thread: 121 small SVDs
    marks = {"design eta": eta}
    if deadbeat:
        marks["deadbeat"] = deadbeat
    return gains, {"spectral radius": rho, "max singular value": sigma}, marks


def _eta_rows(certificate) -> list:
    """The admissible scalar eta rows: the ranges, or "not computed" and why (analysis.gain_ranges)."""
    asymptotic, monotone = certificate.eta_range_asymptotic, certificate.eta_range_monotone
    reason = getattr(certificate, "eta_range_not_computed", None)
    if asymptotic is None and monotone is None:
        return [["admissible scalar eta (rho < 1, ||.||_2 < 1)", "not computed", reason]]
    return [["admissible scalar eta (rho < 1)", _range_text(asymptotic), reason if asymptotic is None else None],
            ["admissible scalar eta (||.||_2 < 1)", _range_text(monotone), reason if monotone is None else None]]


def _range_text(r) -> str:
    if r is None:
        return "not computed"
    if r.empty:
        return "none: no scalar gain converges"
    return f"({r.low:.4g}, {r.high:.4g})"
