# The force commanded at step k is applied at step k + 1 (10 ms actuator delay).
actuator_delay_steps: 1
