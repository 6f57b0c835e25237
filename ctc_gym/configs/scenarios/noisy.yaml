# Gaussian sensor noise on the measured q (1 mm) and qdot (10 mm/s).
sensor_noise: {position: 0.001, velocity: 0.01}
