# Domain randomisation on the elastic shaft: every reset draws the simulated shaft (the
# controller keeps the nominal model); the task is the default quarter turn.
#   motor J1 0.008-0.012 kg m^2, rotor J2 0.025-0.036 kg m^2, stiffness k 1.6-2.4 N m/rad
#   (undamped: the reference needs c = 0); the motor torque unbounded (probability 0.3) or
#   shaft_saturated's 0.025 N m scaled by 1-4; delay 0 or 1 step; sensor noise on the rim points
#   (radius 1 m) up to 0.5 mm and 5 mm/s, i.e. 0.5 mrad and 5 mrad/s.
system: elastic_shaft
force_limit: 0.025
randomize_plant:
  J1: [0.008, 0.012]
  J2: [0.025, 0.036]
  k: [1.6, 2.4]
  force_limit: {scale: [1.0, 4.0], unbounded_probability: 0.3}
  actuator_delay_steps: [0, 1]
  sensor_noise: {position: [0.0, 0.0005], velocity: [0.0, 0.005]}
