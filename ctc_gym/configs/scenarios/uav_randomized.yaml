# Domain randomisation on the planar quadrotor: every reset draws the simulated vehicle (the
# controller keeps the nominal model); the task is the default one.
#   mass 25-30 g, inertia 1.2e-5-1.7e-5 kg m^2; the rotors unbounded (probability 0.3) or
#   uav_saturated's [0, 0.135] N scaled by 1.05-2.2 (0.142-0.297 N each, the largest a
#   Crazyflie-class rotor gives); delay 0 or 1 step; sensor noise up to 0.5 mm and 5 mm/s.
system: uav
force_limit: {lower: [0.0, 0.0], upper: [0.135, 0.135]}
randomize_plant:
  m: [0.025, 0.030]
  J: [1.2e-5, 1.7e-5]
  force_limit: {scale: [1.05, 2.2], unbounded_probability: 0.3}
  actuator_delay_steps: [0, 1]
  sensor_noise: {position: [0.0, 0.0005], velocity: [0.0, 0.005]}
