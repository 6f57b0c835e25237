residual_scale: 0.2
