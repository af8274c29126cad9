name: basin-obj1
description: >-
  Objective I (the paper's agents, path graph 1-2-3-4, Kp = 1, KD = 2, at rest): how far apart can
  Haar-random initial attitudes be and still reach consensus within 0.1 deg by t = 40 s, against
  how many of them the certificate S^1 (V1(0) <= Kp tau_L / 2) covers. 500 members per maximum angle.
base: ../obj1.yaml
set: {integrator.method: rkmk-dop853, integrator.dt: null, integrator.rtol: 1.0e-8, integrator.t_final: 40, output.every: null, output.dt: 0.5}
grid:
  monte_carlo.initial.max_angle_deg: {range: [10, 190, 10]}
monte_carlo:
  count: 500
  seed: 0
  initial: {distribution: haar, max_omega_deg_s: 0}
converged: {disagreement_deg: 0.1}
