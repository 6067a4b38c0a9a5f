# @package _global_
# HAS-incentive (Fig. 5): the interruption incentive removed (eta = 0).
variant_name: has_incentive
scheduler:
  eta: 0.0
