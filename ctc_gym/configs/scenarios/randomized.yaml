# Domain randomisation for a generalist agent: every reset draws the simulated plant (the
# controller keeps the nominal model) and one move as in random_moves.
#   m1 0.8-1.2 kg, m2 0.7-1.4 kg, L 0.9-1.1 m; cart friction viscous 0-0.6 N s/m, Coulomb 0-0.06 N;
#   force limit unbounded (probability 0.3) or 0.3-1.0 N; delay 0, 1 or 2 steps;
#   sensor noise up to 1 mm and 10 mm/s.
randomize_trajectory: {distance: [0.5, 1.0], steepness: [0.8, 1.5], center: [4.0, 8.0]}
randomize_plant:
  m1: [0.8, 1.2]
  m2: [0.7, 1.4]
  L: [0.9, 1.1]
  viscous: [0.0, 0.6]
  coulomb: [0.0, 0.06]
  force_limit: {range: [0.3, 1.0], unbounded_probability: 0.3}
  actuator_delay_steps: [0, 1, 2]
  sensor_noise: {position: [0.0, 0.001], velocity: [0.0, 0.01]}
