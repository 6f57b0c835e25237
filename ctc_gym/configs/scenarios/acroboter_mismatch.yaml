# The planar ACROBOTER with a swinging unit 0.5 kg heavier than its model (+25 %, a carried
# payload) with a 20 % larger inertia, and a connector 0.1 kg heavier.
system: acroboter
plant_params: {m: 2.5, J: 0.06, m_C: 0.6}
