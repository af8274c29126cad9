# Paper §V.1 agents (objective II) on a path that breaks for a while: a switching graph.
name: switching-obj2
description: >-
  The four bodies of paper §V.1 (objective II, as configs/obj2.yaml) on the path 1-2-3-4, whose
  middle link 2-3 fails from t = 0.5 s to t = 4 s (our choice): the pairs {1, 2} and {3, 4} agree
  separately, then the whole network again. No theorem of the paper covers a switching graph
  (its stated future work); lcons says so and reports each segment's connectivity.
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
  schedule:
    - {at: 0, kind: path}
    - {at: 0.5, kind: edges, edges: [[1, 2], [3, 4]]}   # the link 2-3 is down
    - {at: 4.0, kind: path}
controller: {Kp: 1.0, KD: 2.0, P: [1.0, 1.0, 1.0]}
integrator: {method: rkmk4, dt: 1.0e-3, t_final: 12.0}
output: {every: 10}
