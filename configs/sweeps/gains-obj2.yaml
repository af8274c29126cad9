name: gains-obj2
description: >-
  The §V.1 scenario (objective II, the paper's agents and initial states, path graph) over a
  7 x 7 grid of gains: the time after which the attitudes stay within 0.1 deg of each other.
base: ../obj2.yaml
grid:
  controller.Kp: {logspace: [0.25, 16, 7]}
  controller.KD: {logspace: [0.25, 16, 7]}
converged: {disagreement_deg: 0.1}
