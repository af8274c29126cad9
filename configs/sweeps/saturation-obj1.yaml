name: saturation-obj1
description: >-
  Objective I with the paper's agents (Kp = 1, KD = 2, path graph) from Haar-random attitudes up to
  180 deg, tumbling at up to 30 deg/s per axis, when each body's torque is bounded in norm (the
  actuators clip the commanded torque, its direction kept): the paper's law against the chordal and
  geodesic baselines, bounds 0.005 to 3 N m, 5 draws per point. How often, how fast, and at what
  peak torque they agree within 0.1 deg by t = 60 s.
base: ../obj1.yaml
set: {integrator.method: rkmk-dop853, integrator.dt: null, integrator.rtol: 1.0e-7, integrator.t_final: 60,
      output.every: null, output.dt: 0.5}
grid:
  controller.law: [paper, chordal, geodesic]
  actuation.saturation.torque: [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 3.0]
monte_carlo:
  count: 5
  seed: 0
  initial: {distribution: haar, max_angle_deg: 180, max_omega_deg_s: 30}
converged: {disagreement_deg: 0.1}
