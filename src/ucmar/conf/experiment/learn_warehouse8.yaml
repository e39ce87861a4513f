# @package _global_
# Issue 11's learning budget on warehouse with 8 agents (the family's preset env, conf/env/warehouse.yaml):
# 100k frames (800k agent-steps) with the guidance channels
# (env.observation=guided, DHC/DCC's; the paper's observation is env.observation=pogema)
# and algo.precision=auto (bf16 only where the CPU has AMX or AVX512-BF16), about 3 minutes per run on a 2-core Xeon with AMX
# with one thread (docs/performance.md has the timings on an AVX2-only EPYC too).
# This budget already meets the targets on every seed measured (docs/results.md), so the
# preset keeps it instead of the 600k frames of learn_random8 and learn_mazes8.
# ucmar is the strategy; comm=none and the others override it.
defaults:
  - override /env: warehouse
  - override /comm: ucmar
env:
  observation: guided
algo:
  total_frames: 100000
