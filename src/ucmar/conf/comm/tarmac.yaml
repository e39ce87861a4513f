# TarMAC: signature/query/value attention over all active agents, R rounds, no gate.
name: tarmac
messenger: tarmac
gate: constant
gate_value: 1.0
rounds: 2
selector: {radius: null, top_k: null, distance: chebyshev}
