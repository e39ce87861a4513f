# python -m ucmar.evaluate: evaluate a checkpoint on held-out instances (see ucmar/evaluate.py).
#   python -m ucmar.evaluate checkpoint=runs/RUN/checkpoint.pt env=mazes episodes=32
# env: null = the checkpoint's own env; env=<preset> takes a preset of conf/env (random,
# mazes, warehouse; `file` for maps.yaml files: env.map_options.path=... map_name=...),
# which may then be edited (env.size=16, env.map_options.density=0.3, ...). Only
# env.obs_radius and env.observation must match the checkpoint (the network's input is
# (C, 2R+1, 2R+1), C = 3 or 7 with env.observation=guided).
defaults:
  - base_evaluate
  - env: null
  - _self_
  - override hydra/job_logging: stdout

checkpoint: ???
episodes: 32
num_agents: null     # overrides the env's agent count (zero-shot scaling)
references: false    # also evaluate uniform_random and astar on the same instances
out: null            # null: <checkpoint's folder>/eval/<family>_n<N>/
num_threads: null
benchmark: null         # a POGEMA-benchmark experiment YAML (maps.yaml beside it): docs/environment.md
benchmark_agents: null  # e.g. [8,32]: these agent counts of its num_agents grid
benchmark_maps: null    # e.g. 16: the first 16 maps of its map_name grid
benchmark_published: null  # random | mazes: draw that set's published rows (dashed) in benchmark.png
benchmark_pad: false    # true: pad its maps to one shape as POGEMA draws a map's outside (one batch, faster)
eval:
  seed: null         # null: the checkpoint's eval.seed (the instances of its results.json)
  num_envs: 8
  greedy: false
  # shield: none    # pibt: CS-PIBT rewrites the checkpoint's actions, centralised (beyond the paper);
  #                 # pibt_local: each agent's step over its view; *_swap: with PIBT's swap operation

# write nothing but the results: no outputs/ folder, no .hydra/, no log file
hydra:
  output_subdir: null
  run:
    dir: .
  sweep:
    dir: .
    subdir: .
  job:
    chdir: false
