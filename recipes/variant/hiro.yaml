# @package _global_
# HIRO (Nachum et al. 2018): relative subgoals every c = 10 steps, the goal transition,
# the off-policy correction, TD3 at both levels. Updates as in the authors' code (the HRAC
# repository's HIRO): the low level every env step, the high level every 10.
defaults:
  - /algorithm: hiro        # algorithm: hiro, with its own sections at their defaults
variant_name: hiro
optim:
  low_updates_per_frame: 1.0
  high_updates_per_frame: 0.1
