name: delay-obj1
description: >-
  Objective I with the paper's agents (J = diag(0.23, 0.28, 0.35) kg m^2, KD = 2, path graph
  1-2-3-4) when every link delays what it carries by the same time (the relative model: each agent
  uses relative attitudes that old, its own rate current; constant history before t = 0). Haar-random
  attitudes at rest up to 60 deg, 5 draws per point, delay x Kp: how often, and how fast, the agents
  agree within 0.1 deg by t = 60 s. The linearised loop's exact delay margin (docs/plant.md, the
  stiffest axis J3 = 0.35) falls as Kp rises: 1.69, 0.79, 0.36, 0.17 s at Kp = 0.5, 1, 2, 4.
base: ../obj1.yaml
set: {integrator.method: rkmk-dop853, integrator.dt: null, integrator.rtol: 1.0e-7, integrator.t_final: 60,
      output.every: null, output.dt: 0.5}
grid:
  controller.Kp: [0.5, 1.0, 2.0, 4.0]
  communication.delay.seconds: [0.0, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0, 1.3, 1.6, 2.0]
monte_carlo:
  count: 5
  seed: 0
  initial: {distribution: haar, max_angle_deg: 60, max_omega_deg_s: 0}
converged: {disagreement_deg: 0.1}
