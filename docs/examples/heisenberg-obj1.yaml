# A group of your own: objective I on the Heisenberg group H(3) (docs/groups.md).
name: heisenberg-obj1
description: >-
  Objective I on the Heisenberg group, loaded from heisenberg.py beside this file; four agents on a
  path, unit inertia, Kp = 1, KD = 2, 10 s.
group: {python: "heisenberg:Heisenberg"}
objective: 1
agents:
  inertia: [1.0, 1.0, 1.0]
  initial:                          # g = exp(algebra), algebra coordinates (x, y, z); body velocity
    - {algebra: [0.0, 0.0, 0.0]}
    - {algebra: [1.0, -0.5, 0.3], velocity: [0.1, 0.0, 0.0]}
    - {algebra: [-0.4, 1.2, -1.0]}
    - {algebra: [0.8, 0.9, 2.0]}
graph: {kind: path}
controller: {Kp: 1.0, KD: 2.0, P: [1.0, 1.0, 1.0]}
integrator: {method: rkmk-dop853, rtol: 1.0e-8, t_final: 10.0}
output: {dt: 0.05}
