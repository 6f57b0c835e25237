# The hoisting gantry crane's default task (lift the payload 0.5 m, traverse 1.5 m, lower it
# again, in 15 s), unbounded inputs.
system: crane_hoist
