# The planar quadrotor carrying 5 g more than its model (+19 %) with a 20 % larger inertia.
system: uav
plant_params: {m: 0.032, J: 1.68e-5}
