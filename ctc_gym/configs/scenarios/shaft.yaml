# The elastic shaft's default task: the rotor turns a quarter turn (rotor angle, general servo).
system: elastic_shaft
