name: sampling-obj2
description: >-
  The §V.1 setting (objective II, the paper's agents, Kp = 1, KD = 2, path graph) when neighbours'
  information arrives in samples, held between them (zero-order hold of the relative attitudes and
  rates; each agent's own rate current): the paper's law against the chordal baseline's distributed
  relative damping, sample periods 10 to 500 ms, Haar-random attitudes up to 60 deg with rates up to
  10 deg/s, 5 draws per point. How often, and how fast, they agree within 0.1 deg by t = 30 s. The
  chordal law's input is then piecewise constant; its linearisation, discretised exactly, is stable
  for periods below 0.067 s (the lightest axis, J1 = 0.23 kg m^2; docs/plant.md).
base: ../obj2.yaml
set: {integrator.dt: 0.01, integrator.t_final: 30, output.every: 50}
grid:
  controller.law: [paper, chordal]
  communication.sample_period_s: [0.01, 0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.15, 0.2, 0.3, 0.5]
monte_carlo:
  count: 5
  seed: 0
  initial: {distribution: haar, max_angle_deg: 60, max_omega_deg_s: 10}
converged: {disagreement_deg: 0.1}
