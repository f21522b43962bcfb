# Adaptive ILC for friction compensation on a 3-link wafer-handling arm ([LSWT], ILC-NOTES
# section 9): the proposed adaptive ILC (learning) against PD-type ILC with a Q-filter and the
# baseline adaptive ILC of Choi and Lee (compare), 5 trials each, 16 s motion at 1 ms.
name: robot-ailc-3dof
description: >
  3-link SCARA-type wafer handler in the horizontal plane with Stribeck friction in every joint,
  two extend/retract motions (16 s, 1 ms sampling); proposed adaptive ILC vs baseline vs PD-ILC.
plant:
  kind: planar_manipulator
  masses: [5.0, 3.0, 1.0]              # kg: upper arm, forearm, wafer blade (with wafer)
  lengths: [0.35, 0.30, 0.20]          # m, joint to joint
  com: [0.175, 0.15, 0.10]             # m, centre of mass from the proximal joint (mid-link)
  inertia: [0.051, 0.0225, 0.00333]    # kg m^2 about the c.o.m.: uniform rods, m l^2 / 12
  rotor_inertia: [0.8, 0.4, 0.1]       # kg m^2, motor inertia reflected through the gear (J_m N^2)
  friction:                            # Stribeck (L.2): N m, N m, N m s/rad, rad/s, rad/s
    - {fbrk: 4.0, fc: 3.0, f: 2.0, vst: 0.1, vcoul: 0.05}
    - {fbrk: 3.0, fc: 2.0, f: 1.5, vst: 0.1, vcoul: 0.05}
    - {fbrk: 1.5, fc: 1.0, f: 0.5, vst: 0.1, vcoul: 0.05}
  disturbance:                         # repetitive torque d(t) per joint, N m (cable drag, cogging)
    - "0.3*sin(0.8*t)"
    - "0.2*sin(1.2*t)"
    - "0.1*sin(2*t)"
feedback: {kind: pd, L: [30, 15, 4], a: 10}   # u_f = L z, z = e' + a e; L in N m s/rad, a in 1/s
task:
  dt: 0.001                            # s, 1 kHz controller
  # Extend to station A, retract, extend to station B, retract (joint angles in rad):
  # q2 = -2 q1, q3 = q1 moves the blade radially with a fixed orientation.
  waypoints:
    - [0.0, 0.0, 0.0]
    - [0.9, -1.8, 0.9]
    - [0.0, 0.0, 0.0]
    - [-0.9, 1.8, -0.9]
    - [0.0, 0.0, 0.0]
  move_times: [3, 3, 3, 3]             # s per move (minimum-jerk)
  dwell_times: [0.5, 1.0, 0.75, 1.0, 0.75]   # s before the first move and after each: 16 s in all
  # RK4 steps per sample. The stiffest mode, peak friction slope 85 N m s/rad over the smallest
  # eigenvalue of M (0.11 kg m^2), is ~780 1/s: 0.78 per 1 ms step, inside RK4's stability
  # limit (2.78). The report's step-halving check (1 -> 2 sub-steps) shows q changing < 1e-7 rad.
  substeps: 1
learning: {law: ailc, beta: 0.5, gamma: 200}
compare:
  - {law: ailc_baseline, beta: 0.5, gamma: 200}
  - {law: pd_ilc, beta: 0.5, q_filter: {cutoff: 0.02, order: 2}}   # 10 Hz zero-phase Q-filter
verify: {trials: 5}
