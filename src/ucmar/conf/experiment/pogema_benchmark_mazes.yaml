# @package _global_
# Training for the POGEMA benchmark's protocol on Mazes (on_target="nothing", 128 steps, soft
# collisions): benchmark_mazes maps (ucmar.envs.maps.benchmark_ranges), 16 agents while
# training (the shared policy runs at any count: evaluate at 8-64). Behaviour cloning of
# LaCAM (algo.imitation.expert=lacam, beyond the paper): LaCAM solves every 16-agent maze
# instance measured and half of the 32-agent ones (python -m ucmar.analysis.planner_reference), so 16
# agents is where it gives whole solved episodes within the budget. The rest as
# pogema_benchmark_random: guidance channels, sender offsets, every agent in the radius.
defaults:
  - pogema_benchmark_random
env:
  family: benchmark_mazes
  num_agents: 16
algo:
  imitation:
    expert: lacam
    agents: null  # env.num_agents alone (LaCAM solves half the 32-agent mazes measured)
    # no aggregation round (the default rounds=0): LaCAM solves none of the 48-64-agent
    # mazes measured, so it has few labels to give there, and no round was validated on Mazes
