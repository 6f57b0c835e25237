# Unmodelled cart friction: viscous 0.5 N s/m and Coulomb 0.05 N (tanh-smoothed over 1 mm/s).
friction: {viscous: 0.5, coulomb: 0.05}
