# A positioning axis whose moving mass changes with the payload: G(s) = 1/(m s^2 + c s).
# The feed-forward is parameterised by the reference's acceleration scaled by the measured
# mass and by its velocity, u_ff = theta_1 m r'' + theta_2 r' (+ a constant), so the learned
# theta carries over to a heavier payload and to scaled moves without further learning.
name: mass-scheduled-feedforward
description: >
  Mass-scheduled parameterised feed-forward on a mass-damper axis (m = 1 kg, c = 0.5 N s/m) in
  a PD loop, learned over 15 trials of a 1 m minimum-jerk move in 2 s, with the actuator's 12 N limit on
  the feed-forward. The learned theta is then applied to moves scaled by 0.5 and 2 and to a
  2 kg payload.
plant:
  kind: transfer_function
  num: [1]
  den: ["mass", 0.5, 0]         # m s^2 + c s, m in kg, c in N s/m
  dt: 0.01                      # s
feedback:                       # discrete PD: kp = 40 N/m, kd = 8 N s/m, backward difference
  kind: transfer_function
  num: [840, -800]              # (kp + kd/dt) z - kd/dt
  den: [1, 0]
task:
  samples: 300                  # 3 s
  reference: "10*min(t/2, 1)**3 - 15*min(t/2, 1)**4 + 6*min(t/2, 1)**5"   # m
  variables: {mass: 1.0}        # kg
learning:
  law: parameterised
  target: {law: p_type, eta: 40}   # N/m: about 1/(low-frequency gain of the loop), not 1/h_1
  basis:
    - {kind: reference, derivative: 2, scale_by: mass}
    - {kind: reference, derivative: 1}
    - {kind: constant}
  bounds:
    u: {lower: -12, upper: 12}  # N: the actuator's limit (not reached: the ideal feed-forward peaks near 1.7 N)
verify:
  trials: 15
  generalisation: {scales: [0.5, 2.0], variables: {mass: 2.0}}
