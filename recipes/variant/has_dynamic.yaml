# @package _global_
# HAS-dynamic (Fig. 5): the dynamic part removed, a switch forced at every decision:
# static scheduling SS(k), HIDIO's scheduling.
defaults:
  - /algorithm: has        # algorithm: has, with its own sections at their defaults
variant_name: has_dynamic
scheduler:
  termination: always
