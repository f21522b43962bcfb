name: identified-markov
description: >
  A design model identified from one recorded trial, checked against the machine it came from.
  The machine is a first-order axis G(s) = 2 / (0.05 s + 1), zero-order hold at dt = 0.01 s,
  known here only to simulate its trial: from rest, white excitation u of std 1 and measurement
  noise of std 0.01 (identified_markov_trial.csv). optilc identify fitted 200 Markov parameters
  to that trial (identified_markov.csv, whose comments give the trial's sha256, the estimated
  delay and the noise). The P-type law is designed on the FIR model of those parameters, and
  verify.actual runs it on the true G.
# How the two CSV files were made (tests/test_identify.py repeats it and compares):
#   plant = optilc.models.from_transfer_function([2], [0.05, 1], dt=0.01, continuous=True)
#   rng = numpy.random.default_rng(0)
#   u = rng.standard_normal((1000, 1)); n = 0.01 * rng.standard_normal((1000, 1))
#   y = TwoDofLoop(plant=plant).simulate(u, zeros((1000, 1))).y + n
#   optilc.machine.trial_files.write_signals_csv("identified_markov_trial.csv", 0.01 * arange(1000), {"y": y, "u": u})
#   identified_markov.csv = optilc.machine.identify.identify("identified_markov_trial.csv").csv_text()
plant:
  kind: markov
  dt: 0.01                       # s, read off the trial's t
  markov: identified_markov.csv  # h_0 .. h_199; h_0 is below the noise, written as 0
task:
  samples: 300                   # 3 s
  reference: "1 - cos(pi*t)"     # out and back, starting at rest
learning:
  # eta h_1 = 0.29: |1 - eta G(z) z| <= 0.84 at every frequency, so the error's 2-norm falls every
  # trial, by about 0.6 a trial at low frequency (eta G(1) = 1.6).
  law: p_type
  eta: 0.8
  delay: 1                       # the estimated delay
verify:
  trials: 30
  actual: {kind: transfer_function, num: [2], den: [0.05, 1]}   # the true machine, zoh at dt
