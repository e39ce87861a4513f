# @package _global_
# Issue 11's learning budget on warehouse with 8 agents (the family's preset env, conf/env/warehouse.yaml):
# 600k frames (4.8M agent-steps) with bf16 autocast of the encoder and the guidance
# channels (env.observation=guided, DHC/DCC's; the paper's observation is
# env.observation=pogema), sized to stay under 60 minutes of this 2-core machine with one
# thread. ucmar is the strategy; comm=none and the others override it.
# What this budget reaches, and which targets it meets or misses: docs/results.md.
defaults:
  - override /env: warehouse
  - override /comm: ucmar
env:
  observation: guided
algo:
  total_frames: 600000
  precision: bf16
