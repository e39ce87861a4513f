# Local parallel multirun with joblib: python -m ucmar.run -m hydra/launcher=local ...
# Each job gets one torch thread (set num_threads) so that jobs do not fight for cores.
defaults:
  - joblib
n_jobs: 2
