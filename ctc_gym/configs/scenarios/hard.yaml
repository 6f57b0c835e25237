# Saturation, heavy payload and friction together.
force_limit: 0.3554
plant_params: {m2: 1.3}
friction: {viscous: 0.5, coulomb: 0.05}
