"""The paper's analyses (Section 7), each a command that reads run directories::

    python -m ucmar.analysis.uncertainty    runs=DIR  # Fig. 3: dH, value uncertainty, gate rate
    python -m ucmar.analysis.strategies     runs=DIR  # Fig. 4: radar of none/always/random/ucmar
    python -m ucmar.analysis.cost_utility   runs=DIR  # Fig. 5: ES against communication cost
    python -m ucmar.analysis.prior_methods  runs=DIR  # Fig. 6: radar against IC3Net, TarMAC, MAPPO
    python -m ucmar.analysis.generalization runs=DIR  # Fig. 7, Table 1: OOD families, team sizes

Each writes a PNG, a CSV and a markdown table into ``out`` (default
``docs/results/<name>/``). Two more read one checkpoint (output beside it)::

    python -m ucmar.analysis.failures     checkpoint=C  # why agents fail, in classes
    python -m ucmar.analysis.gate_control checkpoint=C  # own gate vs a random gate at its
                                                        # rate vs all open, paired

and some print their tables only (arguments ``key=value``; ``runs=`` may repeat, each a run
folder or a glob)::

    python -m ucmar.analysis.run_comparison       runs=GLOB baseline=L  # over seeds, paired
    python -m ucmar.analysis.benchmark_comparison runs=GLOB baseline=L  # the same, benchmark files
    python -m ucmar.analysis.gate_threshold       runs=GLOB  # success against tau_g
    python -m ucmar.analysis.gate_persistence     runs=GLOB  # closed-gate run lengths
    python -m ucmar.analysis.gate_precision       run=DIR    # gate vs the teacher's target
    python -m ucmar.analysis.message_ablation     runs=GLOB  # messages on and off
    python -m ucmar.analysis.message_path_init               # message path and gate at init
    python -m ucmar.analysis.planner_reference    files=EXPERIMENT.yaml  # the planners
    python -m ucmar.analysis.learning                        # train and evaluate seeds

Shared pieces, one job per module: :mod:`~ucmar.analysis.runs`
(finding and reading run directories), :mod:`~ucmar.analysis.methods` (method ids, labels,
styles), :mod:`~ucmar.analysis.aggregate` (seed aggregation),
:mod:`~ucmar.analysis.radar` (radar normalisation), :mod:`~ucmar.analysis.report`
(tables, CSV and markdown files), :mod:`~ucmar.analysis.cli` (the shared command line),
:mod:`~ucmar.analysis.plots` (radar figures); ``docs/reproduce.md`` gives the commands
that make every figure.
"""
