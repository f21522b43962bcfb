"""Robot learning laws of [LSWT] (ILC-NOTES section 9): PD-type ILC, adaptive ILC, baseline.

All three run inside the loop ``u = u_f + u_c + u_l`` with the PD feedback ``u_f = L z``,
``z = e' + a e``, ``e = q_d - q``; they differ in the compensation ``u_c`` and in what is
carried from trial j to trial j+1 (this module; the trial itself is :mod:`optilc.simulation.robot`):

- ``pd_ilc``: ``u_c = 0``; ``u_l^{j+1} = Q(u_l^j + beta L z^j)`` (Q a zero-phase low-pass, or
  the identity);
- ``ailc`` (proposed): ``u_c = M(q) q_d'' + C(q, q') q_d' + G(q) + a (M(q) e' + C(q, q') e) +
  Y(q') theta_hat`` (M, C, G known, friction adapted), ``u_l^{j+1} = u_l^j + beta L z^j``,
  ``theta_hat' = Gamma Y(q')' z`` within the trial and ``theta_hat^{j+1}(0) = theta_hat^j(T)``;
- ``ailc_baseline`` (Choi and Lee 2000): ``u_c = (M(q) - M(q_d)) q_d'' + (C(q, q') -
  C(q_d, q_d')) q_d' + G(q) - G(q_d) + (Y(q') - Y(q_d')) theta_hat + a (M(q) e' + C(q, q') e)``,
  adapted with the regressor ``Y_e = Y(q') - Y(q_d')``; the learned ``u_l`` has to supply the
  whole inverse dynamics along the reference.

Sign of the adaptation (our derivation, checked by the tests). With the plant
``M q'' + C q' + G + Y theta + d = u`` and ``z = e' + a e``::

    M z' = M q_d'' + a M e' - M q''
         = M q_d'' + a M e' + C q' + G + Y theta + d - u,    C q' = C q_d' + a C e - C z,

so for the proposed ``u_c`` the closed loop is ``M z' + C z + L z = Y theta~ + d - u_l`` with
``theta~ = theta - theta_hat``. For ``W = z'Mz/2 + theta~' Gamma^{-1} theta~/2`` and
``M' - 2C`` skew-symmetric::

    W' = z'(M z' + M' z/2) - theta~' Gamma^{-1} theta_hat'
       = -z'Lz + z'(d - u_l) + theta~'(Y'z - Gamma^{-1} theta_hat'),

which the choice ``theta_hat' = + Gamma Y' z`` reduces to ``W' = -z'Lz + z'(d - u_l)``.
Across trials, with ``u~^j = u_l* - u_l^j`` (``u_l* = d`` for ailc) and
``u_l^{j+1} = u_l^j + beta L z^j``, the composite energy::

    V^j = 1/(2 beta) int_0^T u~^j' L^{-1} u~^j dt + theta~^j(0)' Gamma^{-1} theta~^j(0) / 2

changes by ``V^{j+1} - V^j = -(1 - beta/2) int z'Lz dt - z^j(T)'M z^j(T)/2 <= 0`` when
``z^j(0) = 0`` (each trial starts on the reference), ``L = L' > 0`` and ``0 < beta < 2``
(here ``0 < beta <= 1``). The argument is in continuous time; the loop runs at a 1 ms
sample time (zero-order hold), where it holds to O(dt); the tests check V^j on the designs.
For the baseline the same bookkeeping holds with ``u_l* = M(q_d) q_d'' + C(q_d, q_d') q_d' +
G(q_d) + F(q_d') + d`` up to the term ``(Y(q') - Y(q_d')) theta~``, which is what the baseline's
adaptation cancels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optilc.errors import SpecError
from optilc.laws.q_filter import ZeroPhaseLowPass

__all__ = ["Ailc", "AilcBaseline", "PdIlc", "RobotLaw"]


@dataclass(frozen=True)
class RobotLaw:
    """Cross-trial part of a robot learning law.

    Parameters
    ----------
    beta : float
        Learning gain in (0, 1]: ``u_l^{j+1} = u_l^j + beta L z^j``.
    gamma : (p,) ndarray or None
        Diagonal of the adaptation gain Gamma (p = 3n friction parameters); None without
        adaptation.
    theta0 : (p,) ndarray or None
        theta_hat of trial 0 at t = 0 (default zeros).
    q_filter : ZeroPhaseLowPass or None
        Zero-phase low-pass applied to the updated learning input.
    """

    beta: float
    gamma: np.ndarray | None = None
    theta0: np.ndarray | None = None
    q_filter: ZeroPhaseLowPass | None = None

    #: Law name as in specs and summary.json.
    name = "robot"
    #: "none", "model" (proposed) or "baseline": which u_c the trial computes.
    compensation = "none"

    def __post_init__(self):
        if not (np.isfinite(self.beta) and 0 < self.beta <= 1):
            raise SpecError(f"expected a learning gain in (0, 1], got {self.beta!r}", path="learning.beta")
        if self.gamma is not None:
            gamma = np.asarray(self.gamma, dtype=float).reshape(-1)
            if not np.all(np.isfinite(gamma)) or np.any(gamma < 0):
                raise SpecError(f"expected adaptation gains >= 0, got {gamma.tolist()}", path="learning.gamma")
            object.__setattr__(self, "gamma", gamma)
        if self.theta0 is not None:
            object.__setattr__(self, "theta0", np.asarray(self.theta0, dtype=float).reshape(-1))

    @property
    def adaptive(self) -> bool:
        return self.gamma is not None

    def initial_theta(self, p: int) -> np.ndarray:
        """(p,) theta_hat^0(0)."""
        if self.theta0 is None:
            return np.zeros(p)
        if self.theta0.size != p:
            raise SpecError(f"expected {p} initial estimates (3 per joint), got {self.theta0.size}",
                            path="learning.theta0")
        return self.theta0.copy()

    def gamma_vector(self, p: int) -> np.ndarray:
        """(p,) diagonal of Gamma (zeros without adaptation)."""
        if self.gamma is None:
            return np.zeros(p)
        if self.gamma.size == 1:
            return np.full(p, self.gamma[0])
        if self.gamma.size == 3 and p % 3 == 0:
            return np.tile(self.gamma, p // 3)
        if self.gamma.size != p:
            raise SpecError(f"expected 1, 3 or {p} adaptation gains, got {self.gamma.size}", path="learning.gamma")
        return self.gamma.copy()

    def next_learning_input(self, u_l: np.ndarray, z: np.ndarray, L: np.ndarray) -> np.ndarray:
        """(N, n) ``u_l^{j+1} = Q(u_l^j + beta L z^j)`` from (N, n) u_l^j and z^j."""
        updated = u_l + self.beta * z @ np.asarray(L).T
        return self.q_filter.apply(updated) if self.q_filter is not None else updated

    def next_theta(self, theta_end: np.ndarray) -> np.ndarray:
        """theta_hat^{j+1}(0) = theta_hat^j(T)."""
        return np.array(theta_end, dtype=float)

    def parameters(self) -> dict:
        """The law's parameters as plain data (summary.json)."""
        out = {"beta": float(self.beta)}
        if self.gamma is not None:
            out["gamma"] = self.gamma.tolist()
        if self.theta0 is not None:
            out["theta0"] = self.theta0.tolist()
        if self.q_filter is not None:
            out["q_filter"] = {"cutoff": self.q_filter.cutoff, "order": self.q_filter.order}
        return out


@dataclass(frozen=True)
class PdIlc(RobotLaw):
    """Standard PD-type ILC with a Q-filter: ``u_l <- Q(u_l + beta L z)``, no compensation."""

    name = "pd_ilc"
    compensation = "none"

    def __post_init__(self):
        if self.gamma is not None:
            raise SpecError("PD-type ILC does not adapt: expected no gamma", path="learning.gamma")
        super().__post_init__()


@dataclass(frozen=True)
class Ailc(RobotLaw):
    """Proposed adaptive ILC of [LSWT]: known M, C (and G), adapted friction, learned u_l."""

    name = "ailc"
    compensation = "model"

    def __post_init__(self):
        if self.gamma is None:
            object.__setattr__(self, "gamma", np.array([1.0]))
        super().__post_init__()


@dataclass(frozen=True)
class AilcBaseline(RobotLaw):
    """Baseline adaptive input of Choi and Lee (2000), [LSWT] appendix."""

    name = "ailc_baseline"
    compensation = "baseline"

    def __post_init__(self):
        if self.gamma is None:
            object.__setattr__(self, "gamma", np.array([1.0]))
        super().__post_init__()
