# The planar ACROBOTER's default task with bounded inputs [F_A, W0, W1, W2, T] in N: the climber
# force at 3 N (61 % of the reference's peak 4.95 N) and the fan at its 5 N rating; the winches
# keep a margin over their loads (24.9 N and 11.9 N at most in the reference).
system: acroboter
force_limit: [3.0, 30.0, 15.0, 15.0, 5.0]
