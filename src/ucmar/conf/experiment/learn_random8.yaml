# @package _global_
# Issue 11's learning budget on random with 8 agents (the family's preset env, conf/env/random.yaml):
# 600k frames (4.8M agent-steps) with the guidance channels
# (env.observation=guided, DHC/DCC's; the paper's observation is env.observation=pogema)
# and algo.precision=auto (bf16 only where the CPU has AMX or AVX512-BF16), about 15 minutes per run on a 2-core Xeon with AMX
# with one thread (docs/performance.md has the timings on an AVX2-only EPYC too).
# ucmar is the strategy; comm=none and the others override it.
# What this budget reaches, and which targets it meets or misses: docs/results.md.
defaults:
  - override /env: random
  - override /comm: ucmar
env:
  observation: guided
algo:
  total_frames: 600000
