# The hoisting crane carrying a payload 10 % heavier than its model (1.1 kg), on a trolley 20 %
# heavier (1.2 kg) with a 20 % heavier winch drum (0.12 kg): the controller's gravity
# compensation falls short and the payload sags.
system: crane_hoist
plant_params: {m1: 1.2, m2: 1.1, m_w: 0.12}
