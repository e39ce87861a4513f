# Random gate: Bernoulli(gate_p) each agent-step; sweep gate_p over 0.25, 0.5, 0.75.
name: random
messenger: attention
gate: random
gate_p: 0.5
selector: {radius: 5.0, top_k: 4, distance: chebyshev}
