# A mismatched cart-pole measured as in `noisy` (1 mm, 10 mm/s): payload 1.3 kg, rope 1.05 m
# and 0.5 N s/m of viscous cart friction that the controller's model leaves out.
plant_params: {m2: 1.3, L: 1.05}
friction: {viscous: 0.5}
sensor_noise: {position: 0.001, velocity: 0.01}
