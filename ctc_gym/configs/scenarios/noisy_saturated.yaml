# The paper's saturated case (|F| <= 0.3554 N) measured as in `noisy` (1 mm on q, 10 mm/s on
# q-dot): under noise the raw controller chatters between its bounds.
force_limit: 0.3554
sensor_noise: {position: 0.001, velocity: 0.01}
