name: link-failures-obj1
description: >-
  Objective I (the paper's agents, path graph 1-2-3-4, Kp = 1, KD = 2, at rest) when links fail:
  each link fails at rate_hz and is repaired after outages of mean 2 s (a two-state Markov process,
  every member its own failure history and Haar-random attitudes up to 90 deg). How often, and how
  fast, the agents still agree within 0.1 deg by t = 60 s, against the failure rate. 100 members
  per rate.
base: ../obj1.yaml
set:
  graph.failures: {rate_hz: 0.0, mean_outage_s: 2.0, seed: 0}
  integrator.method: rkmk-dop853
  integrator.dt: null
  integrator.rtol: 1.0e-8
  integrator.t_final: 60
  output.every: null
  output.dt: 0.5
grid:
  graph.failures.rate_hz: [0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0]
monte_carlo:
  count: 100
  seed: 0
  initial: {distribution: haar, max_angle_deg: 90, max_omega_deg_s: 0}
converged: {disagreement_deg: 0.1}
