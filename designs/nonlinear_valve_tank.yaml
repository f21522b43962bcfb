# A non-linear batch-filling process: a tank fed through a valve with a saturating flow
# characteristic, learned by P-type ILC and, side by side, by Newton ILC with the exact trial
# Jacobian from CasADi (ILC-NOTES section 7, [SA] 5.4.2).
name: nonlinear-valve-tank
description: >
  Level h (m) of a 0.5 m^2 tank with laminar outflow 0.01 m^2/s * h, fed through a valve whose
  flow saturates with the opening u (%): q = 0.02 m^3/s * tanh(u / 40 %), the opening limited to
  0..100 % by the actuator. The batch raises the level from 0.5 m to 1.5 m and back over 20 min
  (60 samples of 20 s), starting from 0.5 m with the valve closed. The valve's gain falls by a
  factor 2.3 over the operating range, so a fixed P-type gain must respect the largest gain
  (eta < 2/g_h from the instantaneous-gain bounds) and converges slowly where the gain is small;
  Newton ILC uses the local Jacobian and converges quadratically.
plant:
  kind: ode
  states: {h: "(qmax*tanh(u/u0) - kout*h)/area"}   # m/s
  inputs: [u]                                       # valve opening, %
  outputs: {level: h}                               # m
  parameters:
    area: 0.5      # m^2, tank cross-section
    kout: 0.01     # m^2/s, laminar outflow coefficient (time constant area/kout = 50 s)
    qmax: 0.02     # m^3/s, flow of the fully open valve
    u0: 40         # %, opening scale of the valve characteristic
  initial_state: {h: 0.5}                           # m
  dt: 20                                            # s
  substeps: 4                                       # RK4 step 5 s (|lambda| h = 0.1)
actuator: {lower: 0, upper: 100}                    # the valve opening, %
task:
  samples: 60                                       # 20 min
  reference: "0.5 + 1.0*(1 - cos(pi*t/600))/2"      # m: 0.5 -> 1.5 -> 0.5
learning: {law: p_type, eta: 20}                    # %/m, inside 0 < eta < 2/g_h (~122)
compare:
  - {law: newton, beta: 1.0}                        # full Newton step, exact Jacobian
verify:
  trials: 10
