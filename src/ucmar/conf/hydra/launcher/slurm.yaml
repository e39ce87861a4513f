# SLURM cluster via hydra-submitit-launcher (pip install "ucmar[cluster]"):
#   python -m ucmar.run -m hydra/launcher=slurm hydra.launcher.partition=cpu +sweep=strategies
defaults:
  - submitit_slurm
timeout_min: 240
cpus_per_task: 4
mem_gb: 16
nodes: 1
tasks_per_node: 1
gpus_per_node: 0
array_parallelism: 64
