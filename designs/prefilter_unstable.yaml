# Set-point pre-filter structure (ILC-NOTES section 6, Fig. 5.2a of [SA]) on an open-loop
# unstable plant. Learning directly on G would work through a lifted H with cond ~ 1e6 (the
# report computes it); in the pre-filter structure the law learns a set-point correction rho
# through the stabilised loop T = GK / (1 + GK) (cond ~ 6e2), and the plant input stays K's.
name: prefilter-unstable
description: >-
  Unstable second-order axis G(s) = 1/((s - 1)(s + 3)) (a pole at +1/s, time constant 1 s),
  stabilised by a discrete PD controller; a lead-lag set-point pre-filter with Ke from the loop's
  position error; a non-causal FIR learning filter acting on the set-point.
# G(s) = 1 / ((s - 1)(s + 3)) = 1 / (s^2 + 2 s - 3), output in m, input in N (unit mass
# scaled): zero-order hold at dt = 0.05 s (20 samples per time constant of the unstable pole).
plant: {kind: transfer_function, num: [1], den: {roots: [1, -3]}, dt: 0.05}
# PD K(s) = kp + kd s with kp = 12 N/m, kd = 4 N s/m puts the continuous closed-loop poles at
# s^2 + 6 s + 9 = (s + 3)^2. Discretised with a backward difference:
# K(z) = kp + kd (1 - z^-1) / dt = (92 z - 80) / z (discrete, the default for feedback).
# It is type 0: T(1) = K(1) G(1) / (1 + K(1) G(1)) = 12 (-1/3) / (1 - 4) = 4/3, so the
# position error is e_p = 1 - 4/3 = -1/3 and Ke = 1 / (1 - e_p) = 0.75.
feedback: {kind: transfer_function, num: [92, -80], den: [1, 0]}
structure: prefilter               # s = Q r + rho, u = K (s - y); the law learns rho
# Q(s) = Ke (0.2 s + 1) / (0.5 s + 1): alpha < beta slows the set-point and cuts the loop's
# overshoot on trial 0; gain auto is Ke = 0.75 from e_p (DC gain of r -> y is then one).
prefilter: {alpha: 0.2, beta: 0.5, gain: auto, method: zoh}
task:
  samples: 100                     # N = 100, t = 0 ... 4.95 s
  # A 1 m move, critically damped with 0.5 s time constants: r(0) = 0 and r'(0) = 0. A reference
  # that starts with a slope (1 - exp(-2 t)) asks for an input step at t = 0 that the loop can
  # only follow by chattering: the FIR filter then inverts the sampling zero of T at z = -0.967
  # and the set-point alternates sign every sample (designs/counterexample_prefilter_chatter.yaml).
  reference: "1 - (1 + 2*t)*exp(-2*t)"
# A non-causal FIR learning filter (20 taps before and after the current sample), designed on a
# frequency grid for |1 - L T| as small as possible: T is low-pass with a small first Markov
# parameter (h_1 = 0.11), for which a P-type gain converges only slowly or non-monotonically.
learning: {law: fir, taps_before: 20, taps_after: 20}
units: {time: s, outputs: m, inputs: N}
verify:
  trials: 15
  # The same loop around a plant whose unstable pole is 10 % faster (1.1/s): the pre-filter
  # keeps the design's Ke (Q belongs to the controller), the law the design's filter.
  actual: {kind: transfer_function, num: [1], den: {roots: [1.1, -3]}}
