# A 2x2 coupled plant with an uncertain input matrix: the per-sample gain eta (2x2) is
# synthesised to minimise the robust convergence rate over three vertex plants, with a common
# quadratic Lyapunov certificate (LMI, bisection on the rate; ILC-NOTES section 4).
name: robust-mimo-2x2
description: >
  Two coupled first-order axes, x' = A x + B u, y = x (time constants 1 s and 0.5 s), with an input
  matrix B that varies between three vertex plants (gains -20 % to +20 %, coupling 0.1 to 0.5).
  Open-loop learning (no feedback) with a robust MIMO per-sample gain eta, verified on the
  design model and on 8 plants drawn from the convex hull of the vertices.
plant:
  kind: state_space
  A: [[-1.0, 0.2], [0.1, -2.0]]      # 1/s
  B: [[1.0, 0.3], [0.2, 1.0]]
  C: [[1, 0], [0, 1]]
  dt: 1.0                            # s: slow sampling keeps h_1 dominant in the lifted H
task:
  samples: 40                        # 40 s
  reference: ["sin(0.5*t)", "1 - exp(-t)"]
learning:
  law: robust_eta
  objective: spectral_radius
uncertainty:
  kind: vertices
  plants:
    - {kind: state_space, A: [[-1.0, 0.2], [0.1, -2.0]], B: [[0.8, 0.1], [0.1, 0.8]], C: [[1, 0], [0, 1]]}
    - {kind: state_space, A: [[-1.0, 0.2], [0.1, -2.0]], B: [[1.2, 0.5], [0.3, 1.2]], C: [[1, 0], [0, 1]]}
    - {kind: state_space, A: [[-1.0, 0.2], [0.1, -2.0]], B: [[1.0, 0.5], [0.0, 0.8]], C: [[1, 0], [0, 1]]}
  samples: 8
  seed: 1
verify:
  trials: 15
