# @package _global_
# nearest on random (paper Section 6); override anything on the command line.
defaults:
  - override /env: random
  - override /comm: nearest
