# Top-k nearest within R_comm, attention, gate always open (ucmar without its gate).
name: nearest
messenger: attention
gate: constant
gate_value: 1.0
selector: {radius: 5.0, top_k: 4, distance: chebyshev}
