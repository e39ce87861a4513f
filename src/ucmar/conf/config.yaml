# ucmar's root config. Every group's schema is a dataclass in ucmar/config/schema.py, and the
# dataclasses hold every default: the group files below write only what a preset changes
# (ExperimentConfig() is what this file composes to without overrides).
# docs/configuration.md lists every key. Default: ucmar on an 8-agent 12x12 Random map,
# a few minutes on 2 CPU cores.
defaults:
  - base_config
  - env: random
  - comm: ucmar
  - model: default
  - algo: mappo
  - logger: csv
  - _self_
  - override hydra/job_logging: stdout  # no run.log (ucmar logs nothing through logging)

run_dir: ${hydra:runtime.output_dir}

hydra:
  # .hydra/ is written by ucmar.run itself, after every check passed and only once per run
  output_subdir: null
  callbacks:
    new_folders:  # so that a refused run can remove the folder made for it
      _target_: ucmar.hydra_app.NewFolderRecorder
  run:
    dir: runs/${now:%Y%m%d-%H%M%S}_${comm.name}_${env.family}_n${env.num_agents}_s${seed}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    # every job's own folder; the analyses read each run's config.yaml, not this name
    subdir: ${hydra.job.num}_${comm.name}_${env.family}_n${env.num_agents}_s${seed}
  job:
    chdir: false

