# @package _global_
# ic3net on warehouse (paper Section 6); override anything on the command line.
defaults:
  - override /env: warehouse
  - override /comm: ic3net
