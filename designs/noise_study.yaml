# Example 5.1's loop with measurement noise new in every trial: a Monte Carlo batch of seeded
# runs against the stationary covariance of ILC-NOTES section 5 (learning amplifies noise).
name: noise-study
description: >
  P-type learning (eta = 9.2) on the Example 5.1 loop with white measurement noise of standard
  deviation 0.05, new every trial. 40 seeded runs of 25 trials; the measured error's RMS
  settles at the noise floor that the covariance Sigma_e = H Sigma_u H' + W predicts.
plant:      {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}
feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}
task:
  samples: 60
  reference: "sin(0.16*t) + square(0.2*t)"
  disturbance: {output: "0.4*sin(0.96*t)"}
learning:   {law: p_type, eta: 9.2}
verify:
  trials: 25
  noise: {output_std: 0.05, seed: 3, runs: 40}
