# The elastic shaft: the rotor turns a quarter turn (arctan move, steepness 2 1/s, centre 6 s).
# The rotor angle is no coordinate: the general-servo controller (velocity+acceleration level).
name: shaft
system: elastic_shaft
model: {J1: 0.01, J2: 0.03, k: 2.0, c: 0.0, r: 1.0}
controller: {Kp: [0.08, 0.08, 0.024, 0.024], Kd: [0.2, 0.2, 0.12, 0.12], h: 0.01}
plant: {alpha: 5.0, beta: 5.0, force_limit: null}
trajectory: {x0: 0.0, duration: 12.0, moves: [{distance: 1.5707963267948966, steepness: 2.0, center: 6.0}]}
