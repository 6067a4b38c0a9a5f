# @package _global_
# HAS (paper Sec. 3): k = 3, adaptive switch with beta_eta, at the defaults.
defaults:
  - /algorithm: has        # algorithm: has, with its own sections at their defaults
variant_name: has
