# @package _global_
# Issue 11's learning budget on mazes with 8 agents (the family's preset env, conf/env/mazes.yaml):
# 600k frames (4.8M agent-steps) with the guidance channels
# (env.observation=guided, DHC/DCC's; the paper's observation is env.observation=pogema)
# and algo.precision=auto (bf16 only where the CPU has AMX or AVX512-BF16), about 15-20 minutes per run on a 2-core Xeon with AMX
# with one thread (docs/performance.md has the timings on an AVX2-only EPYC too).
# Episodes of 128 steps (the family's 64 bind even for A*, which reaches SR 0.64 at 64
# steps and 0.76 at 128 on the same instances), collected whole: 8 envs x 128 steps, the
# same 1024 frames per iteration as the other presets.
# ucmar is the strategy; comm=none and the others override it.
# What this budget reaches, and which targets it meets or misses: docs/results.md.
defaults:
  - override /env: mazes
  - override /comm: ucmar
env:
  observation: guided
  max_steps: 128
algo:
  total_frames: 600000
  num_envs: 8
  rollout_steps: 128
