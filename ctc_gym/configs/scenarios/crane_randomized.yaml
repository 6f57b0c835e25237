# Domain randomisation on the hoisting crane: every reset draws the simulated plant (the
# controller keeps the nominal model); the task is the default one.
#   trolley m1 0.8-1.2 kg, payload m2 0.9-1.1 kg, winch drum m_w 0.08-0.12 kg, trolley viscous
#   friction 0-0.3 N s/m; the drives unbounded (probability 0.3) or crane_saturated's bounds
#   scaled by 1.05-2 (trolley 0.37-0.7 N, winch pull 10.5-20 N: always able to hold the payload);
#   delay 0 or 1 step; sensor noise up to 1 mm and 10 mm/s.
system: crane_hoist
force_limit: {lower: [-0.35, -10.0], upper: [0.35, 0.0]}
randomize_plant:
  m1: [0.8, 1.2]
  m2: [0.9, 1.1]
  m_w: [0.08, 0.12]
  viscous: [0.0, 0.3]
  force_limit: {scale: [1.05, 2.0], unbounded_probability: 0.3}
  actuator_delay_steps: [0, 1]
  sensor_noise: {position: [0.0, 0.001], velocity: [0.0, 0.01]}
