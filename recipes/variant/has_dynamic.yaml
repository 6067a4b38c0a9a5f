# @package _global_
# HAS-dynamic (Fig. 5): the dynamic part removed, a switch forced at every decision:
# static scheduling SS(k), HIDIO's scheduling.
variant_name: has_dynamic
scheduler:
  termination: always
