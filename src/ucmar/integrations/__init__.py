"""ucmar in the POGEMA ecosystem: a standalone export (:mod:`.export`), pogema-toolbox's
algorithm interface (:mod:`.pogema`) and POGEMA-benchmark experiment files
(:mod:`.benchmark`). Import the submodules directly; this package imports nothing."""
