# The payload is 30 % heavier than the controller believes (1.3 kg vs 1 kg).
plant_params: {m2: 1.3}
