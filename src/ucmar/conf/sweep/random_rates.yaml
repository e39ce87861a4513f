# @package _global_
# Fig. 5: the random gate at three rates.
#   python -m ucmar.run -m +sweep=random_rates
hydra:
  sweeper:
    params:
      comm: random
      comm.gate_p: 0.25,0.5,0.75
      env: random,mazes,warehouse
      seed: 0,1,2
