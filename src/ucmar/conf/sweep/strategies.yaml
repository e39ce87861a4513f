# @package _global_
# Fig. 4 and Fig. 5: the four ablation strategies on every family, three seeds.
#   python -m ucmar.run -m +sweep=strategies
hydra:
  sweeper:
    params:
      comm: none,always,random,ucmar
      env: random,mazes,warehouse
      seed: 0,1,2
