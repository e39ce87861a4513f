# @package _global_
# Issue 11's learning budget on random with 8 agents (the family's preset env, conf/env/random.yaml):
# 600k frames (4.8M agent-steps) with bf16 autocast of the encoder and the guidance
# channels (env.observation=guided, DHC/DCC's; the paper's observation is
# env.observation=pogema), about 15 minutes per run on this 2-core machine with one thread.
# ucmar is the strategy; comm=none and the others override it.
# What this budget reaches, and which targets it meets or misses: docs/results.md.
defaults:
  - override /env: random
  - override /comm: ucmar
env:
  observation: guided
algo:
  total_frames: 600000
  precision: bf16
