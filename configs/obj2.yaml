# Paper §V.1: position and velocity consensus of four rigid bodies (objective II).
name: obj2-paper
description: >-
  Paper §V.1 (objective II; the paper's text says "objective I", see docs/errata.md §5).
  From the paper: J = diag(0.23, 0.28, 0.35) kg m^2, the initial Euler angles and angular
  velocities of Table I, Kp = 1, KD = 2. Our choices (the paper leaves them open): path graph
  1-2-3-4, P = I, alpha = 1, 10 s horizon, RKMK4 with dt = 1 ms.
group: SO3
objective: 2
agents:
  inertia: [0.23, 0.28, 0.35]          # kg m^2, principal axes, every agent
  alpha: 1.0
  initial:                             # ZYX Euler angles (phi, theta, psi) in deg, body rates in deg/s
    - {euler_deg: [20, 20, 20], omega_deg_s: [1, 1, 1]}
    - {euler_deg: [30, 30, 30], omega_deg_s: [2, 2, 2]}
    - {euler_deg: [50, 50, 50], omega_deg_s: [2, 2, 2]}
    - {euler_deg: [70, 70, 70], omega_deg_s: [2, 2, 2]}
graph:
  kind: path
controller: {Kp: 1.0, KD: 2.0, P: [1.0, 1.0, 1.0]}
integrator: {method: rkmk4, dt: 1.0e-3, t_final: 10.0}
output: {every: 10}
