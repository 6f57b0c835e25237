residual_scale: 3.0
