"""The set-point pre-filter of the pre-filter 2DOF structure (Fig. 5.2a, ILC-NOTES section 6).

In the pre-filter structure the loop tracks a filtered, learned set-point::

    s(t)  = (Q r)(t) + rho(t)            rho: the learned reference correction
    u(t)  = K (s - y - n)(t) + d(t)      the plant input is always K of the loop error
    e(t)  = r(t) - y(t)                  the task error, against the unfiltered reference

so ``y = T (Q r + rho) + S v`` with the complementary sensitivity ``T = (I + G K)^{-1} G K`` and
the sensitivity ``S = (I + G K)^{-1}``. Learning acts on rho through T, which is stable when K
stabilises G even when G is not: this is why the structure is used on open-loop unstable plants,
whose own lifted H is badly conditioned (ILC-NOTES section 2).

The classic pre-filter is the lead-lag ``Q(s) = Ke (alpha s + 1) / (beta s + 1)`` with
``Ke = 1 / (1 - e_p)``, ``e_p = 1 - T(1)`` the loop's position error: Ke makes the DC gain of
``r -> y`` one. ``alpha > beta`` speeds the rise; ``alpha < beta`` slows it and cuts overshoot.
:class:`LeadLagPrefilter` is the design; :meth:`LeadLagPrefilter.resolve` turns it into the
:class:`DiscretePrefilter` a loop applies (gain fixed, filter discretised at the loop's dt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import SpecError

__all__ = ['DiscretePrefilter', 'LeadLagPrefilter', 'closed_loop_dc_gain', 'complementary_sensitivity']

#: Discretisation methods that keep the DC gain (z = 1 <-> s = 0), so Ke stays the DC gain of Q.
METHODS = ("zoh", "foh", "tustin", "bilinear", "backward_diff", "euler")


#: |T_ii(1)| below this is "zero": no finite Ke gives the loop a DC gain of one.
DC_GAIN_FLOOR = 1e-8


@dataclass(frozen=True)
class LeadLagPrefilter:
    """A lead-lag set-point pre-filter ``Q(s) = Ke (alpha s + 1) / (beta s + 1)``, per channel.

    Parameters
    ----------
    alpha, beta : float
        Time constants of the numerator and the denominator in seconds, >= 0. ``alpha = beta = 0``
        is a pure gain; ``alpha > 0`` needs ``beta > 0`` (Q must be proper).
    gain : "auto", float or sequence of float
        ``Ke``. ``"auto"``: ``Ke_i = 1 / (1 - e_p,i) = 1 / T_ii(1)`` from the design loop's
        position error (the DC gain of the closed loop at z = 1, per output channel). A number
        (all channels) or one number per output channel.
    method : str
        Discretisation at the loop's dt: one of :data:`METHODS` (default zero-order hold).
    """

    alpha: float = 0.0
    beta: float = 0.0
    gain: float | tuple | str = "auto"
    method: str = "zoh"

    def __post_init__(self):
        for name in ("alpha", "beta"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise SpecError(f"expected a time constant >= 0 in seconds, got {value!r}", path=f"prefilter.{name}")
        if self.alpha > 0 and self.beta == 0:
            raise SpecError(f"Q(s) = Ke (alpha s + 1) / (beta s + 1) with alpha = {self.alpha:g} and beta = 0 is "
                            "improper (a pure derivative); expected beta > 0", path="prefilter.beta")
        if self.method not in METHODS:
            raise SpecError(f"expected one of {', '.join(METHODS)}, got {self.method!r}", path="prefilter.method")
        if isinstance(self.gain, str):
            if self.gain != "auto":
                raise SpecError(f"expected 'auto' or a number, got {self.gain!r}", path="prefilter.gain")
        else:
            gain = np.atleast_1d(np.asarray(self.gain, dtype=float))
            if gain.ndim != 1 or not np.all(np.isfinite(gain)) or np.any(gain == 0):
                raise SpecError(f"expected 'auto' or non-zero finite number(s), got {self.gain!r}",
                                path="prefilter.gain")

    def unit_filter(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients ``(b, a)`` in z^-1 of ``(alpha s + 1) / (beta s + 1)`` discretised at ``dt``.

        ``b[0] + b[1] z^-1 ...`` over ``a[0] + ...`` with ``a[0] = 1``; DC gain ``sum(b)/sum(a) = 1``.
        """
        if self.beta == 0:
            return np.array([1.0]), np.array([1.0])
        import control

        method = "bilinear" if self.method == "tustin" else self.method
        discrete = control.sample_system(control.tf([self.alpha, 1.0], [self.beta, 1.0]), dt, method=method)
        b = np.asarray(discrete.num[0][0], dtype=float)
        a = np.asarray(discrete.den[0][0], dtype=float)
        b = np.concatenate([np.zeros(a.size - b.size), b])  # same length: coefficients of z^-k
        return b / a[0], a / a[0]

    def resolve(self, loop_system, *, dt: float) -> DiscretePrefilter:
        """The pre-filter a loop applies: gain fixed (from ``loop_system`` = T if ``auto``), discretised.

        Parameters
        ----------
        loop_system : control.StateSpace
            The design loop's complementary sensitivity T (ny x ny, discrete at ``dt``).
        dt : float
            Sample time in seconds.

        Raises
        ------
        SpecError
            ``prefilter.gain``: auto with a channel whose closed-loop DC gain T_ii(1) is ~0;
            ``feedback``: auto with a loop that K does not stabilise (no steady state).
        """
        dc = closed_loop_dc_gain(loop_system)
        ny = dc.shape[0]
        position_error = 1.0 - np.diag(dc)
        if isinstance(self.gain, str):
            radius = _closed_loop_radius(loop_system)
            if radius >= 1.0:
                raise SpecError(f"gain auto takes Ke from the loop's steady state, but K does not stabilise the "
                                f"plant (largest closed-loop pole magnitude {radius:.6g} >= 1): choose a "
                                "stabilising feedback controller", path="feedback")
            small = np.flatnonzero(np.abs(np.diag(dc)) < DC_GAIN_FLOOR)
            if small.size:
                raise SpecError(f"gain auto is Ke = 1 / (1 - e_p) = 1 / T(1), but the loop's DC gain T(1) is ~0 on "
                                f"output channel(s) {', '.join(map(str, small))} (T(1) = "
                                f"{np.array2string(np.diag(dc), precision=3)}): the loop does not pass constant "
                                "set-points (a zero at z = 1 in G or K); give prefilter.gain as a number",
                                path="prefilter.gain")
            gain, source = 1.0 / np.diag(dc), "auto"
        else:
            gain = np.atleast_1d(np.asarray(self.gain, dtype=float))
            if gain.size == 1:
                gain = np.full(ny, float(gain[0]))
            elif gain.size != ny:
                raise SpecError(f"expected one gain or one per output channel ({ny}), got {gain.size}",
                                path="prefilter.gain")
            source = "given"
        b, a = self.unit_filter(dt)
        return DiscretePrefilter(alpha=float(self.alpha), beta=float(self.beta), method=self.method, dt=float(dt),
                                 gain=tuple(float(g) for g in gain), gain_source=source,
                                 position_error=tuple(float(p) for p in position_error),
                                 numerator=tuple(b), denominator=tuple(a))


@dataclass(frozen=True)
class DiscretePrefilter:
    """A resolved pre-filter: ``Q_i(z) = gain_i * B(z^-1) / A(z^-1)`` on every output channel i.

    Attributes
    ----------
    alpha, beta : float
        The continuous time constants (s).
    method : str
        Discretisation method.
    dt : float
        Sample time (s).
    gain : tuple of float, length ny
        ``Ke`` per channel.
    gain_source : {"auto", "given"}
        ``auto``: ``Ke = 1 / (1 - e_p)`` of the design loop.
    position_error : tuple of float, length ny
        ``e_p = 1 - T_ii(1)`` of the design loop (the loop the pre-filter was designed for).
    numerator, denominator : tuple of float
        ``B`` and ``A`` in powers of z^-1, ``A[0] = 1``, unit DC gain.
    """

    alpha: float
    beta: float
    method: str
    dt: float
    gain: tuple
    gain_source: str
    position_error: tuple
    numerator: tuple
    denominator: tuple

    @property
    def ny(self) -> int:
        return len(self.gain)

    def resolve(self, loop_system, *, dt: float) -> DiscretePrefilter:
        """Already resolved: the same filter (a loop around another plant keeps the design's Q)."""
        if abs(dt - self.dt) > 1e-12 * self.dt:
            raise SpecError(f"the pre-filter was discretised at {self.dt:g} s, the loop runs at {dt:g} s",
                            path="prefilter")
        return self

    def apply(self, reference: np.ndarray) -> np.ndarray:
        """(N, ny) filtered reference ``Q r``, the filter at rest before sample 0 (one lfilter per trial)."""
        from scipy.signal import lfilter

        r = np.asarray(reference, dtype=float)
        filtered = lfilter(np.asarray(self.numerator), np.asarray(self.denominator), r, axis=0)
        return filtered * np.asarray(self.gain)[None, :]

    def system(self):
        """python-control discrete system of Q (ny x ny, diagonal), for analysis and tests."""
        import control

        channels = [control.tf(g * np.asarray(self.numerator), np.asarray(self.denominator), self.dt)
                    for g in self.gain]
        if len(channels) == 1:
            return control.ss(channels[0])
        return control.append(*[control.ss(c) for c in channels])

    def describe(self) -> str:
        gains = ", ".join(f"{g:.4g}" for g in self.gain)
        shape = ("a pure gain" if self.beta == 0 else
                 f"(alpha s + 1)/(beta s + 1) with alpha = {self.alpha:g} s, beta = {self.beta:g} s, "
                 f"{self.method} at dt = {self.dt:g} s")
        return f"Q = Ke {shape}; Ke = {gains} ({self.gain_source})"


def complementary_sensitivity(plant_system, feedback_system):
    """``T = (I + G K)^{-1} G K``: python-control system from the set-point to y (ny x ny)."""
    import control

    ny = plant_system.noutputs
    identity = control.ss(np.zeros((0, 0)), np.zeros((0, ny)), np.zeros((ny, 0)), np.eye(ny), plant_system.dt)
    return control.feedback(control.ss(plant_system) * control.ss(feedback_system), identity, sign=-1)


def closed_loop_dc_gain(system) -> np.ndarray:
    """(ny, nu) DC gain ``C (I - A)^{-1} B + D`` of a discrete system at z = 1.

    Raises SpecError (path ``feedback``) when the system has a pole at z = 1 (no DC gain).
    """
    import control

    ss = control.ss(system)
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (ss.A, ss.B, ss.C, ss.D))
    n = ss.nstates
    D = D.reshape(ss.noutputs, ss.ninputs)
    if n == 0:
        return D
    A, B, C = A.reshape(n, n), B.reshape(n, ss.ninputs), C.reshape(ss.noutputs, n)
    matrix = np.eye(n) - A
    if np.linalg.cond(matrix) > 1e12:
        raise SpecError("the closed loop has a pole at z = 1 (an integrator left in the loop): its DC gain is "
                        "undefined", path="feedback")
    return C @ np.linalg.solve(matrix, B) + D


def _closed_loop_radius(system) -> float:
    import control

    A = np.atleast_2d(np.asarray(control.ss(system).A, dtype=float))
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
