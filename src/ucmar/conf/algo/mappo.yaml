# MAPPO (shared parameters) with the ucmar loss terms of Eq. 36. Every value is a
# default of AlgoConfig (ucmar/config/schema.py); docs/configuration.md lists them.
