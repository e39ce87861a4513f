# @package _global_
# none on mazes (paper Section 6); override anything on the command line.
defaults:
  - override /env: mazes
  - override /comm: none
