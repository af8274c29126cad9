name: noise-obj2
description: >-
  The §V.1 setting (objective II, the paper's agents, Kp = 1, KD = 2, path graph) with relative
  attitudes sampled every 20 ms and measured with Gaussian noise on the group (the measured relative
  rotation is the true one times exp of a Gaussian rotation vector, std 0.01 to 3 deg per axis; rates
  0.1 deg/s per axis), each member its own noise. The paper's law against the chordal baseline: the
  steady-state disagreement (at t = 20 s) against the noise level, 5 draws per point.
base: ../obj2.yaml
set: {integrator.dt: 0.01, integrator.t_final: 20, output.every: 50,
      communication: {sample_period_s: 0.02, noise: {attitude_deg: 0.01, rate_deg_s: 0.1, seed: 0}}}
grid:
  controller.law: [paper, chordal]
  communication.noise.attitude_deg: [0.01, 0.03, 0.1, 0.3, 1.0, 3.0]
monte_carlo:
  count: 5
  seed: 0
  initial: {distribution: haar, max_angle_deg: 30, max_omega_deg_s: 5}
converged: {disagreement_deg: 1.0}
