# PD-type ILC on a 1-link arm with Stribeck friction ([LSWT] section 4 motivation, ILC-NOTES
# section 9): friction depends on the velocity, which changes from trial to trial, so plain ILC
# learns it slowly; the adaptive schemes are run beside it for comparison. 5 s motion, 10 trials.
name: stribeck-1dof-pdilc
description: 1-link arm (horizontal), Stribeck joint friction, 5 s out-and-back motion, PD-type ILC.
plant:
  kind: planar_manipulator
  masses: [2.0]                        # kg
  lengths: [0.5]                       # m (com defaults to 0.25 m, inertia to m l^2/12 = 0.0417 kg m^2)
  rotor_inertia: [0.2]                 # kg m^2, reflected motor inertia
  friction:
    - {fbrk: 2.0, fc: 1.5, f: 0.8, vst: 0.1, vcoul: 0.05}   # N m, N m, N m s/rad, rad/s, rad/s
feedback: {kind: pd, L: 5, a: 10}      # N m s/rad, 1/s
task:
  dt: 0.001
  waypoints: [[0.0], [1.5], [0.0]]     # rad
  move_times: [2, 2]                   # s
  dwell_times: [0.25, 0.5, 0.25]       # s: 5 s in all
  substeps: 2
learning: {law: pd_ilc, beta: 0.5, q_filter: {cutoff: 0.02}}
compare:
  - {law: ailc, beta: 0.5, gamma: 50}
  - {law: ailc_baseline, beta: 0.5, gamma: 50}
verify: {trials: 10}
