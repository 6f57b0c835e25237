# Domain randomisation on the planar ACROBOTER: every reset draws the simulated robot (the
# controller keeps the nominal model); the task is the default one.
#   climber m_A 4.5-5.5 kg, connector m_C 0.45-0.55 kg, swinging unit m 1.8-2.2 kg with inertia
#   J 0.045-0.055 kg m^2; the inputs unbounded (probability 0.3) or acroboter_saturated's
#   per-input limits scaled by 1-2; delay 0 or 1 step; sensor noise up to 0.5 mm and 5 mm/s.
system: acroboter
force_limit: [3.0, 30.0, 15.0, 15.0, 5.0]
randomize_plant:
  m_A: [4.5, 5.5]
  m_C: [0.45, 0.55]
  m: [1.8, 2.2]
  J: [0.045, 0.055]
  force_limit: {scale: [1.0, 2.0], unbounded_probability: 0.3}
  actuator_delay_steps: [0, 1]
  sensor_noise: {position: [0.0, 0.0005], velocity: [0.0, 0.005]}
