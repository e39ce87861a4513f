# @package _global_
# random on random (paper Section 6); override anything on the command line.
defaults:
  - override /env: random
  - override /comm: random
