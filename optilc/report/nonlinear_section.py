"""Report section and summary entries of the non-linear gain bounds ([SA] 5.4.2, :mod:`optilc.simulation.trial_map`)."""

from __future__ import annotations

import numpy as np

__all__ = ["gain_bounds_section", "gain_bounds_summary"]


def gain_bounds_summary(bounds, law) -> dict:
    """summary.json ``design.gain_bounds``: the sampled range of g(t) and the admissible P-type gains."""
    eta = getattr(law, "eta", None)
    scalar = eta is not None and np.ndim(eta) == 0
    return {"g_low": bounds.g_low, "g_high": bounds.g_high, "delay": bounds.delay, "trials": bounds.trials,
            "sign_definite": bounds.sign_definite,
            "singular_value_range": list(bounds.singular_value_range),
            "eta_range": None if bounds.eta_range.empty else [bounds.eta_range.low, bounds.eta_range.high],
            "eta_inside": (None if not scalar or bounds.eta_range.empty else
                           bool(bounds.eta_range.low < float(eta) < bounds.eta_range.high)),
            "statement": bounds.statement}


def gain_bounds_section(bounds, law, figures, section, *, along=None) -> dict:
    """Section "Non-linear gain bounds": g(t) along the visited trials and what it admits.

    ``along`` (TrajectoryIterations or None) adds the law's iteration linearised at those trials.
    """
    data = gain_bounds_summary(bounds, law)
    rows = [["trajectories evaluated", str(bounds.trials)], ["delay m", str(bounds.delay)]]
    if bounds.g_low is not None:
        rows += [["g_l = min g(t)", f"{bounds.g_low:.6g}"], ["g_h = max g(t)", f"{bounds.g_high:.6g}"]]
    rows += [["singular values of g(t)", f"[{bounds.singular_value_range[0]:.4g}, {bounds.singular_value_range[1]:.4g}]"],
             ["sign-definite", "yes" if bounds.sign_definite else "NO"],
             ["admissible P-type eta", "none" if data["eta_range"] is None else
              f"({data['eta_range'][0]:.4g}, {data['eta_range'][1]:.4g})"]]
    if data["eta_inside"] is not None:
        rows.append(["this design's eta", f"{float(law.eta):.4g}: " + ("inside" if data["eta_inside"] else "OUTSIDE")
                     + " the admissible range"])
    figs = []
    if bounds.g_low is not None:
        curves = {f"trial {k}": bounds.gains[k, :, 0, 0] for k in range(bounds.trials)}
        figs.append({"title": "Instantaneous gain along the trials (design model)",
                     "svg": figures.gain_trace_figure(curves, low=bounds.g_low, high=bounds.g_high),
                     "caption": f"g(t) = dy(t+{bounds.delay})/du_ff(t) from CasADi Jacobians of the loop step, "
                                "along each simulated design-model trial."})
    tables = [{"caption": "Instantaneous gain", "columns": ["quantity", "value"], "rows": rows}]
    paragraphs = [bounds.statement]
    if along is not None:
        paragraphs.append(along.statement)
        tables.append({"caption": "The law's iteration linearised along the trials (trial Jacobians)",
                       "columns": ["trial", "spectral radius", "max singular value"],
                       "rows": [[k, f"{r:.4g}", f"{s_:.4g}"] for k, r, s_ in
                                zip(along.trials, along.spectral_radius, along.max_singular_value)]})
    return section("gain-bounds", "Non-linear gain bounds", paragraphs=paragraphs, tables=tables, figures=figs)
