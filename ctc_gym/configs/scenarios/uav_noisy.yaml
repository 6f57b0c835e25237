# The planar quadrotor's default task under motion capture: 0.5 mm on the positions of its
# centre and arm ends, 5 mm/s on their rates (a Crazyflie-class vehicle in a capture volume).
system: uav
sensor_noise: {position: 0.0005, velocity: 0.005}
