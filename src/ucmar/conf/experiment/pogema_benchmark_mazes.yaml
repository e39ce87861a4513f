# @package _global_
# Training for the POGEMA benchmark's protocol on Mazes (on_target="nothing", 128 steps, soft
# collisions): benchmark_mazes maps (the benchmark's own maze generator,
# ucmar.envs.maps.wall_growth), 32 agents while training (the shared policy runs at any
# count: evaluate at 8-64). Behaviour cloning of LaCAM (algo.imitation.expert=lacam, beyond
# the paper) on both families: 500 LaCAM episodes on these mazes at 32 agents and, beside
# them (algo.imitation.extra_sets), the Random preset's 1000 at each of 32 and 64 agents on
# benchmark_random maps. On the report file (3 seeds x 128 maps) this beat the Random
# preset on Mazes at 8-32 agents (CSR@32 +0.10) and, on the two seeds it has, the Mazes-only
# clone at 16 agents that was this preset before 2026-12-24 (CSR@32 +0.11)
# (docs/results/pogema_benchmark/mazes_beside_random_2026-12-24.md). On these mazes LaCAM
# solves 0.94 of the 32-agent instances measured, 0.84 at 48 and 0.50 at 64
# (python -m ucmar.analysis.planner_reference). The rest as pogema_benchmark_random:
# guidance channels, sender offsets, every agent in the radius. The preset of before:
# env.num_agents=16 algo.imitation.episodes=1000 algo.imitation.extra_sets=[].
defaults:
  - pogema_benchmark_random
env:
  family: benchmark_mazes
  num_agents: 32
algo:
  imitation:
    expert: lacam
    episodes: 500
    agents: null  # env.num_agents alone on Mazes
    extra_sets:
      - {family: benchmark_random, agents: 32, episodes: 1000}
      - {family: benchmark_random, agents: 64, episodes: 1000}
    # no aggregation round (the default rounds=0): none was validated on Mazes
