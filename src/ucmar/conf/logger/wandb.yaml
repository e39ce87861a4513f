# Offline by default: no login, no network. `logger.mode=online` for an account.
backend: wandb
mode: offline
project: ucmar
progress: true
