# The planar quadrotor's default task (1 m sideways at 1 m altitude in 6 s), unbounded thrust.
system: uav
