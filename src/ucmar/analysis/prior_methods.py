"""Fig. 6: radar charts of ucmar against IC3Net, TarMAC and MAPPO (no communication).

    python -m ucmar.analysis.prior_methods runs=multirun/reduced [out=docs/results/prior_methods]
        [methods=ucmar,ic3net,tarmac,none] [families=random,mazes,warehouse] [num_agents=8]

The same computation as :mod:`ucmar.analysis.strategies` (held-out SR, ES, SOC, makespan,
collisions; per-seed means, then mean and 95% interval across seeds; every radar axis
oriented so that larger is better) with the prior methods; ``none`` is labelled MAPPO.
Writes ``prior_methods.png``, ``prior_methods.csv`` and ``prior_methods.md``.
"""

from __future__ import annotations

from ucmar.analysis.strategies import run_radar

NAME = "prior_methods"
DEFAULT_METHODS = ("ucmar", "ic3net", "tarmac", "none")


def main(argv=None):
    return run_radar(NAME, __doc__, DEFAULT_METHODS, argv, mappo=True,
                     what="Comparison with prior methods", figure="Fig. 6")


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
