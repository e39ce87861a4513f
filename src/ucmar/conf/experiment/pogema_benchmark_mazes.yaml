# @package _global_
# Training for the POGEMA benchmark's protocol on Mazes (on_target="nothing", 128 steps, soft
# collisions): benchmark_mazes maps (the benchmark's own maze generator,
# ucmar.envs.maps.wall_growth), 16 agents while training (the shared policy runs at any
# count: evaluate at 8-64). Behaviour cloning of LaCAM (algo.imitation.expert=lacam, beyond
# the paper): on these mazes LaCAM solves every 8-24-agent instance measured, 0.94 at 32,
# 0.84 at 48 and 0.50 at 64 (python -m ucmar.analysis.planner_reference). The 16 agents were
# chosen on the stand-in mazes of before 2026-12-22 (LaCAM solved half the 32-agent ones
# there) and are not re-chosen on these: cloning at 32 and 48 agents was not shown better
# (docs/results/pogema_benchmark/mazes_2026-12-22.md). The rest as
# pogema_benchmark_random: guidance channels, sender offsets, every agent in the radius.
defaults:
  - pogema_benchmark_random
env:
  family: benchmark_mazes
  num_agents: 16
algo:
  imitation:
    expert: lacam
    agents: null  # env.num_agents alone
    # no aggregation round (the default rounds=0): none was validated on Mazes
