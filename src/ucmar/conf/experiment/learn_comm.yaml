# @package _global_
# Issue 12's setting where communication is needed: learn_warehouse8 (Warehouse 10x20,
# 8 agents, guided, 100k frames, bf16, about 3 minutes per run on one thread) with
# messages that say where their sender stands (comm.relative_position=5, beyond the
# papers: Shaw et al. 2018's relative positions in every messenger, docs/components.md).
# Here always-on beats no communication on SR and ES, 5 seeds (docs/experiment-log.md, "A setting
# where communication is needed"); without the offsets it does not. ucmar is the
# strategy; comm=none (for which the clip is moot) and the others override it.
defaults:
  - learn_warehouse8
  - _self_
comm:
  relative_position: 5
