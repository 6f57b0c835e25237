# The paper's Fig. 4: the cart force saturates at |F1| <= 0.3554 N (49 % of the reference's peak).
name: saturated
system: cartpole
model: {m1: 1.0, m2: 1.0, L: 1.0, g: 9.81}
controller: {Kp: [8.0, 0.8, 0.8], Kd: [20.0, 4.0, 4.0], h: 0.01}
plant: {alpha: 5.0, beta: 5.0, force_limit: 0.3554}
trajectory: {x0: 0.0, duration: 15.0, moves: [{distance: 1.0, steepness: 1.5, center: 6.0}]}
