# @package _global_
# ic3net on random (paper Section 6); override anything on the command line.
defaults:
  - override /env: random
  - override /comm: ic3net
