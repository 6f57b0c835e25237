# The hoisting crane with weak drives: the trolley force within ±0.35 N (the move's reference
# needs up to 0.52 N) and the winch able only to pull, at most 10.0 N (holding the payload
# takes 9.81 N, the reference's lift up to 10.07 N).
system: crane_hoist
force_limit: {lower: [-0.35, -10.0], upper: [0.35, 0.0]}
