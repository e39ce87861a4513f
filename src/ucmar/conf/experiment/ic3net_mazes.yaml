# @package _global_
# ic3net on mazes (paper Section 6); override anything on the command line.
defaults:
  - override /env: mazes
  - override /comm: ic3net
