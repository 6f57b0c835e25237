residual_scale: 0.002
system: elastic_shaft
