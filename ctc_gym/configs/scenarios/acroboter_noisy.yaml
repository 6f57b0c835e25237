# The planar ACROBOTER's default task measured at room scale: 1 mm on every point (climber,
# connector, the swinging unit's points) and 10 mm/s on their rates.
system: acroboter
sensor_noise: {position: 0.001, velocity: 0.01}
