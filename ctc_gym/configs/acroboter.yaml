# The planar ACROBOTER: carry the swinging unit 1 m sideways and 0.2 m up in 6 s, the climber
# leading by 0.1 s, the main winch lifting 0.2 m and the unit tilting to 13.8 deg (zB).
# Gains per coordinate [xA, xC, zC, l0, xG, zG, xB, zB, l1, l2] (the model's defaults:
# diag(M) (w^2, 2w), w = 5 rad/s). Unbounded inputs.
name: acroboter
system: acroboter
model: {m_A: 5.0, m_C: 0.5, m_w0: 0.1, m: 2.0, J: 0.05, d: 0.15, a: 0.15, b: 0.15, m_w1: 0.1, m_w2: 0.1, g: 9.81}
controller:
  Kp: [125.0, 12.5, 12.5, 2.5, 105.56, 105.56, 55.56, 55.56, 2.5, 2.5]
  Kd: [50.0, 5.0, 5.0, 1.0, 42.22, 42.22, 22.22, 22.22, 1.0, 1.0]
  h: 0.01
plant: {alpha: 5.0, beta: 5.0, force_limit: null}
trajectory:
  duration: 6.0
  xA: {x0: 0.0, moves: [{distance: 1.0, steepness: 2.0, center: 2.9}]}
  l0: {x0: 1.0, moves: [{distance: -0.2, steepness: 2.0, center: 3.0}]}
  xG: {x0: 0.0, moves: [{distance: 1.0, steepness: 2.0, center: 3.0}]}
  zG: {x0: -1.55, moves: [{distance: 0.2, steepness: 2.0, center: 3.0}]}
  zB: {x0: -1.55, moves: [{distance: 0.24, steepness: 2.0, center: 3.0}]}
