estimator: kalman+disturbance
residual_scale: 0.05
system: crane_hoist
