backend: tensorboard
mode: offline
project: ucmar
progress: true
