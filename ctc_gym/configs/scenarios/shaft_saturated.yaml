# The elastic shaft with the motor torque limited to 0.025 N m (about half the reference's peak).
system: elastic_shaft
force_limit: 0.025
