# Example 5.2 of [SA] (ILC-NOTES section 8): the plant and loop of Example 5.1, the reference
# 1 - exp(-0.3 t), no disturbance, and a feed-forward parameterised by three regressors,
# refitted every trial by least squares to u_ff + eta [e(1..N-1), 0].
name: example-5-2
description: >
  Parameterised feed-forward u_ff = Psi theta with the regressors exp(-0.3 t), 1 and
  t exp(-0.6 t) ([SA] Example 5.2), refitted each trial to the P-type target
  u_ff + 9.2 e(t+1). Compare with example_5_2_two_regressors.yaml (without t exp(-0.6 t)).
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
    - {kind: power_exponential, power: 1, rate: 0.6}
verify:
  trials: 20
  generalisation: {scales: [0.5, 2.0]}
  published:
    source: "[SA] Example 5.2"
    final_error: 0.004
    measure: "\"quadratic error\" (the book does not define it further)"
    note: >
      The book reports a final quadratic error of 0.004 with three regressors and 0.02 with two.
      The ratio (about 5) is reproduced here; the scale is not: the book's numbers are about ten
      times our sum of squares over the 60 samples, and no measure built from this trial's error
      samples (sum of squares, mean square, 2-norm, or the integral of e^2 over 0..88.5 s) gives
      them. The book's trial length or error signal may differ from ILC-NOTES' description.
