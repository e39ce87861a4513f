# @package _global_
# Fig. 6: ucmar against IC3Net, TarMAC and MAPPO (no communication).
#   python -m ucmar.run -m +sweep=prior_methods
hydra:
  sweeper:
    params:
      comm: ucmar,ic3net,tarmac,none
      env: random,mazes,warehouse
      seed: 0,1,2
