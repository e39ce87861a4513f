"""The paper's analyses (Section 7), each a command that reads run directories::

    python -m ucmar.analysis.uncertainty    runs=DIR  # Fig. 3: dH, value uncertainty, gate rate
    python -m ucmar.analysis.strategies     runs=DIR  # Fig. 4: radar of none/always/random/ucmar
    python -m ucmar.analysis.cost_utility   runs=DIR  # Fig. 5: ES against communication cost
    python -m ucmar.analysis.prior_methods  runs=DIR  # Fig. 6: radar against IC3Net, TarMAC, MAPPO
    python -m ucmar.analysis.generalization runs=DIR  # Fig. 7, Table 1: OOD families, team sizes

Each writes a PNG, a CSV and a markdown table into ``out`` (default
``docs/results/<name>/``). Shared pieces (finding runs, seed aggregation, radar
normalisation) are in :mod:`ucmar.analysis.common`, figures in :mod:`ucmar.analysis.plots`;
``docs/reproduce.md`` gives the commands that make every figure.
"""
