# Paper §V.2: four rigid bodies track a reference known only to agent 1 (objective III).
name: obj3-paper
description: >-
  Paper §V.2 (objective III). From the paper: J = diag(0.23, 0.28, 0.35) kg m^2, Table I
  initial states, Kp = 20, KD = 10, w_r(t) = 10 (sin, cos, sin)(2 pi t / 8) deg/s. Our choices
  (the paper's figure of the graph is missing): out-tree r->1, 1->2, 1->3, 3->4; R_r(0) = I,
  P = I, alpha = 1, 10 s horizon, RKMK4 with dt = 1 ms.
group: SO3
objective: 3
agents:
  inertia: [0.23, 0.28, 0.35]
  alpha: 1.0
  initial:
    - {euler_deg: [20, 20, 20], omega_deg_s: [1, 1, 1]}
    - {euler_deg: [30, 30, 30], omega_deg_s: [2, 2, 2]}
    - {euler_deg: [50, 50, 50], omega_deg_s: [2, 2, 2]}
    - {euler_deg: [70, 70, 70], omega_deg_s: [2, 2, 2]}
graph:
  kind: edges
  directed: true                       # [a, b]: b receives from a
  edges: [[r, 1], [1, 2], [1, 3], [3, 4]]
controller: {Kp: 20.0, KD: 10.0, P: [1.0, 1.0, 1.0]}
reference:
  euler_deg: [0, 0, 0]
  omega_deg_s:
    kind: sinusoid
    amplitude: [10, 10, 10]            # deg/s
    frequency_hz: [0.125, 0.125, 0.125]
    phase_deg: [0, 90, 0]              # (sin, cos, sin)
integrator: {method: rkmk4, dt: 1.0e-3, t_final: 10.0}
output: {every: 10}
