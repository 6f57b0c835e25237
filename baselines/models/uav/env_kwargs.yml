estimator: kalman+disturbance
residual_scale: 0.006
system: uav
