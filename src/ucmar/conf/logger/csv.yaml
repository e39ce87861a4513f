backend: csv
mode: offline
project: ucmar
progress: true
