# Example 5.1's loop with three non-repetitive sources, new every trial: measurement noise, a
# coloured (first-order) output disturbance and a white-ish input disturbance. A seeded Monte
# Carlo batch against the predicted covariances of the measured and of the true error
# (ILC-NOTES section 5; the sources reach the errors through the sensitivity S).
name: monte-carlo-disturbance
description: >
  P-type learning (eta = 9.2) on the Example 5.1 loop. Every trial draws new measurement noise
  (std 0.02), a first-order output disturbance (std 0.05, pole 0.8) and an input disturbance
  (std 0.3, same colour). 200 seeded runs of 25 trials: per-sample variance of the measured
  and of the true error in the last trial against diag(Sigma) of the prediction.
plant:      {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}
feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}
task:
  samples: 60
  reference: "sin(0.16*t) + square(0.2*t)"
  disturbance: {output: "0.4*sin(0.96*t)"}
learning:   {law: p_type, eta: 9.2}
verify:
  trials: 25
  noise:
    output_std: 0.02
    seed: 11
    runs: 200
    output_disturbance_std: 0.05
    input_disturbance_std: 0.3
    disturbance_pole: 0.8
