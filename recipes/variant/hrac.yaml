# @package _global_
# HRAC (Zhang et al. 2020): HIRO plus the k-step adjacency network and its penalty on the
# high level's subgoals (lambda = 20, margins 1.0 / 1.2).
defaults:
  - /algorithm: hiro        # algorithm: hiro, with its own sections at their defaults
variant_name: hrac
optim:
  low_updates_per_frame: 1.0
  high_updates_per_frame: 0.1
hiro:
  adjacency: true
