# Example 5.1's plant and loop with a constrained norm-optimal update: each trial solves a QP
# (OSQP, warm-started) with a bound on the feed-forward that is active: the learned input
# would otherwise reach about 27.
name: constrained-norm-optimal
description: >
  Norm-optimal ILC (qe = 1, s = 0.001, r = 0) on the Example 5.1 loop, with the feed-forward
  bounded to |u_ff| <= 20 (the unconstrained design peaks near 27) and the total input
  u_ff + u_fb to |u| <= 25. The error stalls at the best error the bounds allow.
plant:      {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}
feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}
task:
  samples: 60
  reference: "sin(0.16*t) + square(0.2*t)"
  disturbance: {output: "0.4*sin(0.96*t)"}
learning:
  law: constrained
  qe: 1.0
  s: 0.001
  r: 0.0
  bounds:
    u_ff: {lower: -20, upper: 20}
    total: {lower: -25, upper: 25}
verify:
  trials: 20
