# @package _global_
# always on warehouse (paper Section 6); override anything on the command line.
defaults:
  - override /env: warehouse
  - override /comm: always
