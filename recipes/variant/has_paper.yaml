# @package _global_
# HAS with the paper read literally and its printed constants: every setting in which the
# defaults depart from them (docs/DESIGN.md, "Settings that differ from the paper"), set back
# in one place. On FetchReach at 30k steps, seed 0, it scored 0.00 (docs/RESULTS.md).
defaults:
  - /algorithm: has        # algorithm: has, with its own sections at their defaults
variant_name: has_paper
scheduler:
  option_dim: 6
  eta: 0.1
  ell: 0.4
  incentive_sign: -1
  incentive_in_target: false
  beta_scale: none
  beta_temperature: 1.0
  cut_segments: keep
low_level:
  input: observation
  action_scale: 1.0
discriminator:
  input: state
