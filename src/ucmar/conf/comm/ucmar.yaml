# ucmar: top-k within R_comm, attention, teacher-supervised student gate (Eq. 13-31).
name: ucmar
messenger: attention
gate: student
tau_g: 0.5
gate_detach: true  # the gate loss trains G_phi only, not the shared encoder
selector: {radius: 5.0, top_k: 4, distance: chebyshev}
teacher: {target: binary, eps: 0.0, eta: 0.1, percentile: null, class_balanced: false}
