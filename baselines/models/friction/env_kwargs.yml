residual_scale: 0.5
