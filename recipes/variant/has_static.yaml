# @package _global_
# HAS-static (Fig. 5): the static part removed, a beta decision every step (k = 1), DS(1).
defaults:
  - /algorithm: has        # algorithm: has, with its own sections at their defaults
variant_name: has_static
scheduler:
  k: 1
