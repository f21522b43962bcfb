"""The reference for bench/bench_certificate.py: bench/norm_optimal_471.yaml's trials, the plain dense way.

What an engineer would write with python-control and numpy alone, no optilc: the Example 5.1 loop
(G(s) = 1.8/((s+1)(s+2)(s+9.5)) with a zero-order hold at 1.5 s, K(z) = (9.55 z - 3.55)/z, the
output disturbance 0.4 sin(0.96 t)) over N = 472 samples; the lifted T of u_ff -> y on the window
(relative degree 1, n = 471); 20 trials of the norm-optimal update (qe = 1, s = 1e-3, r = 0)

    u_{k+1} = u_k + (T'T + s I)^{-1} T' e_k(1 .. n)       (one dense solve per trial)

each trial simulated with ``control.forced_response`` of the closed loop. Prints the error
2-norm of every trial (trial 0 first) as JSON, so the bench can check that both ran the same
trials. Run: ``python bench/plain_norm_optimal.py``.
"""

from __future__ import annotations

import json

import control
import numpy as np

DT, N, TRIALS, S = 1.5, 472, 20, 1e-3


def main():
    G = control.sample_system(control.tf([1.8], np.poly([-1.0, -2.0, -9.5])), DT, method="zoh")
    K = control.tf([9.55, -3.55], [1.0, 0.0], DT)
    to_output = control.feedback(G, K)               # u_ff -> y:  G / (1 + G K)
    tracking = control.feedback(G * K, 1)            # r -> y:     G K / (1 + G K)
    sensitivity = control.feedback(control.tf([1.0], [1.0], DT), G * K)  # v -> y: 1 / (1 + G K)
    t = DT * np.arange(N)
    r = np.sin(0.16 * t) + np.sign(np.sin(0.2 * t))
    v = 0.4 * np.sin(0.96 * t)

    def trial(u_ff):
        y = (control.forced_response(to_output, t, u_ff).outputs + control.forced_response(tracking, t, r).outputs
             + control.forced_response(sensitivity, t, v).outputs)
        return r - y

    impulse = np.zeros(N)
    impulse[0] = 1.0
    h = control.forced_response(to_output, t, impulse).outputs  # Markov parameters h_0, h_1, ...
    n = N - 1  # relative degree 1: u(0 .. N-2) -> y(1 .. N-1)
    T = np.zeros((n, n))
    for i in range(n):
        T[i:, i] = h[1:n + 1 - i]
    u = np.zeros(N)
    norms = []
    for k in range(TRIALS + 1):
        e = trial(u)
        norms.append(float(np.linalg.norm(e)))
        if k < TRIALS:
            u[:n] += np.linalg.solve(T.T @ T + S * np.eye(n), T.T @ e[1:])
    print(json.dumps({"error_norm": norms}))


if __name__ == "__main__":
    main()
