# Always on: attention over all active agents within R_comm (no top-k), gate 1.
name: always
messenger: attention
gate: constant
gate_value: 1.0
selector: {radius: 5.0, top_k: null, distance: chebyshev}
