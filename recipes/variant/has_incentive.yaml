# @package _global_
# HAS-incentive (Fig. 5): the interruption incentive removed (eta = 0).
defaults:
  - /algorithm: has        # algorithm: has, with its own sections at their defaults
variant_name: has_incentive
scheduler:
  eta: 0.0
