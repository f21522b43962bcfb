# Benchmark spec (bench/bench_certificate.py): Example 5.1's plant and loop ([SA] 5.1) with an
# unconstrained norm-optimal law on a 471-sample window (N = 472 samples, relative degree 1):
# the size at which the P-type eta ranges of optilc 0.2 took ~73 s of an 87 s design (issue 11).
name: norm-optimal-471
description: >-
  Norm-optimal ILC (qe = 1, s = 0.001, r = 0) on the Example 5.1 loop, G(s) = 1.8/((s+1)(s+2)(s+9.5))
  with a zero-order hold at 1.5 s and K(z) = (9.55 z - 3.55)/z, over 472 samples (708 s).
plant:      {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}
feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}
task:
  samples: 472
  reference: "sin(0.16*t) + square(0.2*t)"
  disturbance: {output: "0.4*sin(0.96*t)"}
learning: {law: norm_optimal, qe: 1.0, s: 0.001, r: 0.0}
verify:
  trials: 20
