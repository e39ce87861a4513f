# ucmar: top-k within R_comm, attention, teacher-supervised student gate (Eq. 13-31).
# The default strategy: its values are the defaults of CommConfig (ucmar/config/schema.py):
# selector radius 5, top_k 4 (chebyshev); student gate, tau_g 0.5, detached input
# (the gate loss trains G_phi only, not the shared encoder), straight-through gate weight;
# binary teacher target at the 75th dH percentile, class-balanced.
name: ucmar
