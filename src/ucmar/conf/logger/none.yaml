# CSV and JSON are still written; no other backend, no progress bar.
backend: none
mode: disabled
progress: false
