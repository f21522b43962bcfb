# Example 5.2 of [SA] (ILC-NOTES section 8): the plant and loop of Example 5.1, the reference
# 1 - exp(-0.3 t), no disturbance, and a feed-forward parameterised by two regressors (the
# book's twin without t exp(-0.6 t)), refitted every trial to u_ff + eta [e(1..N-1), 0].
name: example-5-2-two-regressors
description: >
  Twin of example_5_2.yaml without the t exp(-0.6 t) regressor: u_ff = Psi theta with
  exp(-0.3 t) and 1 only ([SA] Example 5.2), refitted each trial to the P-type target
  u_ff + 9.2 e(t+1).
plant:      {kind: transfer_function, num: [1.8], den: {roots: [-1, -2, -9.5]}, dt: 1.5}
feedback:   {kind: transfer_function, num: [9.55, -3.55], den: [1, 0]}
task:
  samples: 60
  reference: "1 - exp(-0.3*t)"
learning:
  law: parameterised
  target: {law: p_type, eta: 9.2, delay: 1}
  basis:
    - {kind: exponential, rate: 0.3}
    - {kind: constant}
verify:
  trials: 20
  generalisation: {scales: [0.5, 2.0]}
  published:
    source: "[SA] Example 5.2"
    final_error: 0.02
    measure: "\"quadratic error\" (the book does not define it further)"
    note: >
      The book reports a final quadratic error of 0.004 with three regressors and 0.02 with two.
      The ratio (about 5) is reproduced here; the scale is not: the book's numbers are about ten
      times our sum of squares over the 60 samples, and no measure built from this trial's error
      samples (sum of squares, mean square, 2-norm, or the integral of e^2 over 0..88.5 s) gives
      them. The book's trial length or error signal may differ from ILC-NOTES' description.
