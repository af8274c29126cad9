# Objective II on SE(3): pose and twist consensus of the paper's four bodies.
name: se3-obj2
description: >-
  Objective II on SE(3). From the paper: the rotational inertia J = diag(0.23, 0.28, 0.35) kg m^2
  and the Table I attitudes and body rates, Kp = 1, KD = 2. Our choices (the paper has no
  translation): mass 2 kg per body, starting at the corners of a 2 m tetrahedron with body
  velocities of a few cm/s, path graph 1-2-3-4, P = I, position weight 1 /m^2, 20 s, RKMK DOP853
  at rtol 1e-8 (numpy: SE(3) has no compiled kernels yet).
group: SE3
objective: 2
agents:
  inertia: {mass: 2.0, J: [0.23, 0.28, 0.35]}   # kg; kg m^2, principal axes
  alpha: 1.0
  initial:                                      # ZYX deg, m, deg/s, m/s (body frame)
    - {euler_deg: [20, 20, 20], position: [0, 0, 0], omega_deg_s: [1, 1, 1], velocity: [0.05, 0, 0]}
    - {euler_deg: [30, 30, 30], position: [2, 0, 0], omega_deg_s: [2, 2, 2], velocity: [0, 0.05, 0]}
    - {euler_deg: [50, 50, 50], position: [1, 1.732, 0], omega_deg_s: [2, 2, 2], velocity: [0, 0, 0.05]}
    - {euler_deg: [70, 70, 70], position: [1, 0.577, 1.633], omega_deg_s: [2, 2, 2]}
graph:
  kind: path
controller: {Kp: 1.0, KD: 2.0, P: [1.0, 1.0, 1.0], position_weight: 1.0}
integrator: {method: rkmk-dop853, rtol: 1.0e-8, t_final: 20.0}
output: {dt: 0.05}
