# No communication: MAPPO on local observations (the message is never built).
name: none
messenger: none
gate: constant
gate_value: 0.0
selector: {radius: null, top_k: null, distance: chebyshev}
