# A long trial (2000 samples at 20 ms, 40 s) learned with a non-causal FIR learning filter
# designed on a frequency grid for two vertex plants (second-order-cone program whose size does
# not grow with N), verified with one compiled CasADi call per trial.
name: fir-long-trial
description: >
  Lightly damped positioning loop sampled at 20 ms with a 40 s task (2000 samples). The FIR
  learning filter L(z) has 2 look-ahead and 6 causal taps, designed so that
  |1 - L(e^jw) P_i(e^jw)| stays below the bound on 2048 frequencies for plants with -20 % and
  +20 % gain, and re-checked on a grid 8 times finer. Dense lifted analysis is impossible at
  this length; the FIR certificate is the frequency-domain one.
plant:      {kind: transfer_function, num: [40], den: [1, 4, 40], dt: 0.02}    # wn = 6.3 rad/s, zeta = 0.32
feedback:   {kind: transfer_function, num: [4.5, -2.5], den: [1, 0]}           # PD: kp = 2, kd = 0.05 s (no integrator: u_ff keeps its DC gain)
task:
  samples: 2000
  reference: "sin(0.5*t) + 0.5*sin(1.3*t)"
learning:
  law: fir
  taps_before: 2
  taps_after: 6
  frequencies: 2048
  q_filter: {cutoff: 0.2, order: 2}    # zero-phase Butterworth at 5 Hz (Nyquist 25 Hz)
uncertainty:
  kind: multiplicative
  sigma_m: 0.2
  samples: 3
verify:
  trials: 10
