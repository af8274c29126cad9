# Objective III on SE(2): planar robots tracking a reference that drives a circle.
name: se2-obj3
description: >-
  Objective III on SE(2) (our example; the paper's is on SO(3)): four planar robots of 2 kg and
  0.3 kg m^2 track a reference driving a circle of radius 2 m (0.5 m/s forward, 0.25 rad/s =
  14.32 deg/s), known to robot 1; out-tree r->1->2->3->4. Kp = 2, KD = 3, P = 1, position weight
  1 /m^2, 30 s, RKMK DOP853 at rtol 1e-8.
group: SE2
objective: 3
agents:
  inertia: {mass: 2.0, J: 0.3}          # kg; kg m^2
  initial:                              # deg, m, deg/s, m/s (body frame)
    - {heading_deg: 30, position: [-1, -1]}
    - {heading_deg: -45, position: [1, -2], velocity: [0.2, 0]}
    - {heading_deg: 120, position: [-2, 1]}
    - {heading_deg: 200, position: [2, 2], omega_deg_s: 10}
graph:
  kind: path
  directed: true
controller: {Kp: 2.0, KD: 3.0, P: [1.0], position_weight: 1.0}
reference:
  heading_deg: 0
  position: [0, -2]
  velocity: {kind: constant, value: [0.5, 0.0]}
  omega_deg_s: {kind: constant, value: [14.323944878270580]}
integrator: {method: rkmk-dop853, rtol: 1.0e-8, t_final: 30.0}
output: {dt: 0.05}
