# POGEMA's own Random maps: Bernoulli(density) obstacles. This is the default env: its
# values are the defaults of EnvConfig (ucmar/config/schema.py): 8 agents, 12x12, density 0.2
# (the generator's default, ucmar.envs.maps.random_maps.DEFAULT_DENSITY).
family: random
