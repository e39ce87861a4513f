# Offline by default (LoggerConfig.mode): no login, no network. `logger.mode=online` for an account.
backend: wandb
