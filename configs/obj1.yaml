# Objective I (positions agree, velocities to zero): the paper has no simulation of it.
name: obj1
description: >-
  Objective I, which the paper proves (Theorem 1) but does not simulate. Same agents as §V.1
  (from the paper: J = diag(0.23, 0.28, 0.35) kg m^2, Table I initial states); our choices:
  Kp = 1, KD = 2, path graph 1-2-3-4, P = I, alpha = 1, 10 s, RKMK4 with dt = 1 ms.
group: SO3
objective: 1
agents:
  inertia: [0.23, 0.28, 0.35]
  alpha: 1.0
  initial:
    - {euler_deg: [20, 20, 20], omega_deg_s: [1, 1, 1]}
    - {euler_deg: [30, 30, 30], omega_deg_s: [2, 2, 2]}
    - {euler_deg: [50, 50, 50], omega_deg_s: [2, 2, 2]}
    - {euler_deg: [70, 70, 70], omega_deg_s: [2, 2, 2]}
graph:
  kind: path
controller: {Kp: 1.0, KD: 2.0, P: [1.0, 1.0, 1.0]}
integrator: {method: rkmk4, dt: 1.0e-3, t_final: 10.0}
output: {every: 10}
