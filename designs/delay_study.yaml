# ILC-NOTES section 2 / [SA]: a plant whose first two Markov parameters are tiny (noise hides
# them), so assuming the true delay 1 demands a huge gain (1/h_1 = 10000) and a longer assumed
# delay gives a non-triangular H' whose admissible gain range is computed numerically.
name: delay-study
description: >
  Discrete plant (1e-4 z^2 + 3e-4 z + 0.05) / (z^2 (z - 0.8)): a weak direct path beside a
  three-sample transport lag with a first-order lag. Markov parameters h_1 = 1e-4,
  h_2 = 3.8e-4, h_3 = 0.0503. One excited trial with noise of std 0.005 shows delay 3 (h_1 and
  h_2 are within the noise), so the P-type law assumes delay 3 with eta = 6, inside the range
  where ||I - eta H'||_2 < 1. The delay study sweeps eta for the assumed delays 0 to 4.
plant: {kind: transfer_function, num: [1.0e-4, 3.0e-4, 0.05], den: [1, -0.8, 0, 0], domain: discrete, dt: 1.0}
task:
  samples: 60
  reference: "1 - 0.5*exp(-0.2*t)"
learning: {law: p_type, eta: 6, delay: 3}
verify:
  trials: 20
  delay_study: {delays: [0, 1, 2, 3, 4], gains: 161, gain_range: [0.1, 30000], spacing: log, trials: 8}
  identification: {noise_std: 0.005, parameters: 15, seed: 1, excitation: 1.0, confidence: 0.99}
