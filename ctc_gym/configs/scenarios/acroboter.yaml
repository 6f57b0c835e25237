# The planar ACROBOTER's default task (the swinging unit 1 m sideways and 0.2 m up in 6 s while
# it tilts to 13.8 deg), unbounded inputs.
system: acroboter
