# The hoisting crane's default task measured by sensors of a lab crane's size: 1 mm on every
# coordinate (trolley and winch encoders, a camera on the payload) and 10 mm/s on the rates.
system: crane_hoist
sensor_noise: {position: 0.001, velocity: 0.01}
