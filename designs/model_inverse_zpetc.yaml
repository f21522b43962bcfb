name: model-inverse-zpetc
description: >
  A lightly damped positioning stage (resonance 2 Hz, damping 0.05, a real pole at 10 rad/s) under a
  PD feedback, sampled at 10 ms. Its relative degree 3 gives two sampling zeros, one outside the unit
  circle (z = -3.63): the discrete design map u_ff -> y is non-minimum phase. Model-inverse learning
  with ZPETC cancels the closed loop's poles and the stable zeros and replaces the unstable zero by its
  reversed factor (zero phase error, |G L| from 1 at DC down to 0.32 at Nyquist). A zero-phase
  4th-order Butterworth Q at 1.5 Hz (0.03 of Nyquist) keeps the learning below the resonance, where a
  stage with another resonance would make |1 - L P| large. The trials also run on a stage with its
  resonance 10 % higher and its gain 15 % higher.
plant:      {kind: transfer_function, num: [1579.1], den: {roots: [-10, -0.628+12.55j, -0.628-12.55j]}, dt: 0.01}
feedback:   {kind: transfer_function, num: [5.5, -5.0], den: [1, 0]}    # PD: kp = 0.5, kd = 0.05 s
task:
  samples: 200
  reference: "0.25*(1 - cos(pi*t))**2"                                # a smooth 2 s move out and back
learning:
  law: model_inverse
  alpha: 1.0
  inversion: zpetc
  q: {cutoff: 0.03, order: 4}
  q_apply: zero_phase
  at: input
verify:
  trials: 15
  actual: {kind: transfer_function, num: [2197.5], den: {roots: [-10, -0.691+13.8j, -0.691-13.8j]}}
