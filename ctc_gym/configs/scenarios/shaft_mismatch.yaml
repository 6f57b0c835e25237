# The elastic shaft with a 20 % heavier rotor and a 10 % softer shaft than the controller's model.
system: elastic_shaft
plant_params: {J2: 0.036, k: 1.8}
