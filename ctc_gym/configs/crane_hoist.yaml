# The hoisting gantry crane: lift the payload 0.5 m, traverse 1.5 m, lower it again.
# Gains: the paper's per coordinate for x1, x2, z2; the winch coordinate l gets the cart's
# (it is actuated, like x1). h = 0.01 s as in the paper.
name: crane_hoist
system: crane_hoist
model: {m1: 1.0, m2: 1.0, m_w: 0.1, g: 9.81}
controller: {Kp: [8.0, 0.8, 0.8, 8.0], Kd: [20.0, 4.0, 4.0, 20.0], h: 0.01}
plant: {alpha: 5.0, beta: 5.0, force_limit: null}
trajectory:
  duration: 15.0
  x2: {x0: 0.0, moves: [{distance: 1.5, steepness: 1.0, center: 7.0}]}
  z2: {x0: -1.5, moves: [{distance: 0.5, steepness: 1.5, center: 3.0},
                         {distance: -0.5, steepness: 1.5, center: 11.0}]}
