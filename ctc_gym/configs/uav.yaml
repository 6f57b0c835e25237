# The planar quadrotor (Crazyflie-class): the centre moves 1 m sideways at 1 m altitude in 6 s.
# Gains per coordinate [xG, zG, xB, zB] (the model's defaults: diag(M) (w^2, 2w), w = 10 rad/s).
name: uav
system: uav
model: {m: 0.027, J: 1.4e-5, d: 0.0397, g: 9.81}
controller: {Kp: [3.6, 3.6, 0.9, 0.9], Kd: [0.72, 0.72, 0.18, 0.18], h: 0.01}
plant: {alpha: 5.0, beta: 5.0, force_limit: null}
trajectory:
  duration: 6.0
  xG: {x0: 0.0, moves: [{distance: 1.0, steepness: 3.0, center: 3.0}]}
  zG: {x0: 1.0, moves: [{distance: 0.0}]}
