# @package _global_
# ucmar on mazes (paper Section 6); override anything on the command line.
defaults:
  - override /env: mazes
  - override /comm: ucmar
