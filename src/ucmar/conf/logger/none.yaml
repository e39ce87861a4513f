# CSV and JSON are still written; no other backend, no progress bar.
backend: none
mode: disabled
project: ucmar
progress: false
