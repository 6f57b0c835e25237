estimator: kalman+disturbance
residual_scale: 0.5
system: acroboter
