# The rope is 10 % longer than the controller believes (1.1 m vs 1 m).
plant_params: {L: 1.1}
