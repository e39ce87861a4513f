# IC3Net: masked mean of gated hidden states over all active agents; a binary gate
# action trained by the task reward through the policy gradient only.
name: ic3net
messenger: ic3net
gate: ic3net
selector: {radius: null, top_k: null, distance: chebyshev}
