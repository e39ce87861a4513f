# @package _global_
# Training under the POGEMA benchmark's protocol (issue 11): on_target="nothing" (an agent
# stays on the map after reaching its goal; an episode succeeds when all agents stand on
# their goals at once), 128 steps, soft collisions, random maps drawn as the benchmark's
# generator draws them (17-21 cells a side, density 0.1-0.3, padded with obstacles to
# 21x21; ucmar.envs.maps.benchmark_ranges), 32 agents (the policy is shared by all agents,
# so it runs at any count: evaluate at 8, 32 and 64 with env.num_agents=...).
# ucmar is the strategy; comm=none and the others override it. bf16 autocast of the
# encoder (the AMX path, docs/performance.md). The guidance channels (env.observation=guided,
# DHC/DCC's, which the benchmark's learned methods use too) lift CSR at 8 agents from 0.34
# to 0.90 (docs/results.md); env.observation=pogema gives back the paper's observation.
# PogemaAgent builds the channels inside plain pogema_v0 (docs/deployment.md).
defaults:
  - override /comm: ucmar
env:
  observation: guided
  family: benchmark_random
  size: null
  num_agents: 32
  max_steps: 128
  on_target: nothing
  collision_system: soft
algo:
  rollout_steps: 128
  num_envs: 8
  total_frames: 100000  # about 20 min per run on this 2-core machine (N=32, bf16)
  precision: bf16
