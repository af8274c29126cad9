name: basin-obj3
description: >-
  The §V.2 setting (objective III, out-tree r->1, 1->2, 1->3, 3->4, KD = 10, the sinusoidal
  reference) from Haar-random attitudes at rest: how far outside S^3 tracking still succeeds
  (every agent within 0.1 deg of its neighbours and of the reference at t = 10 s), for three Kp.
base: ../obj3.yaml
set: {integrator.method: rkmk-dop853, integrator.dt: null, integrator.rtol: 1.0e-8, output.every: null, output.dt: 0.1}
grid:
  controller.Kp: [5, 20, 80]
  monte_carlo.initial.max_angle_deg: [45, 90, 135, 180]
monte_carlo:
  count: 100
  seed: 0
  initial: {distribution: haar, max_omega_deg_s: 0}
converged: {disagreement_deg: 0.1}
