# The elastic shaft's quarter turn measured through its rim points (radius 1 m): 0.5 mm and
# 5 mm/s on them, i.e. 0.5 mrad and 5 mrad/s on each disc's angle (a coarse incremental
# encoder on each end of the shaft).
system: elastic_shaft
sensor_noise: {position: 0.0005, velocity: 0.005}
