# The planar quadrotor's default move with weak rotors: thrust in [0, 0.135] N each (hover needs
# 0.1324 N, the move's reference up to 0.1365 N), an asymmetric bound per input.
system: uav
force_limit: {lower: [0.0, 0.0], upper: [0.135, 0.135]}
