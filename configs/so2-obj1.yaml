# Objective I on SO(2): heading agreement of five planar bodies, at rest at the end.
name: so2-obj1
description: >-
  Objective I on SO(2) (our example): five bodies of 0.3 kg m^2 with headings spread over 300 deg
  and some spin agree on a heading and stop; star graph about body 1, Kp = 1, KD = 1.5, P = 1,
  15 s, RKMK4 at dt = 5 ms.
group: SO2
objective: 1
agents:
  inertia: [0.3]                         # kg m^2
  initial:                               # deg, deg/s
    - {heading_deg: 0}
    - {heading_deg: 150, omega_deg_s: 20}
    - {heading_deg: -150}
    - {heading_deg: 75, omega_deg_s: -30}
    - {heading_deg: -90}
graph:
  kind: star
controller: {Kp: 1.0, KD: 1.5}
integrator: {method: rkmk4, dt: 5.0e-3, t_final: 15.0}
output: {every: 4}
