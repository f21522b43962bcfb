name: mimo-feedback-2x2
description: >
  Two coupled thermal zones (heater powers u1, u2 in kW; temperatures y1, y2 in K above ambient)
  under a decentralised discrete PI controller in state space, learning the feed-forward with
  a 2x2 per-sample gain eta = hhat^-1 (I - F), F = 0.7 I, on a 2-output reference with a
  repetitive 2-channel output disturbance.
plant:
  kind: state_space
  A: [[-0.5, 0.1], [0.15, -0.4]]     # 1/min
  B: [[0.8, 0.1], [0.05, 0.6]]       # K/(kW min)
  C: [[1, 0], [0, 1]]
  dt: 0.5                            # min
feedback:
  kind: state_space                  # PI per channel: xk(k+1) = xk + e, u = 0.05 xk + 0.4 e
  A: [[1, 0], [0, 1]]
  B: [[1, 0], [0, 1]]
  C: [[0.05, 0], [0, 0.05]]
  D: [[0.4, 0], [0, 0.4]]
task:
  samples: 120                       # 60 min
  reference: ["2*(1 - cos(pi*t/60))", "1.5*(1 - exp(-t/10))"]
  disturbance: {output: ["0.2*sin(2*pi*t/30)", "-0.1"]}
learning: {law: target, F: 0.7}
verify:
  trials: 20
  actual:
    kind: state_space
    A: [[-0.55, 0.1], [0.15, -0.42]]
    B: [[0.72, 0.12], [0.06, 0.66]]
    C: [[1, 0], [0, 1]]
