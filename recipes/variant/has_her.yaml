# @package _global_
# Beyond the paper: HAS with hindsight relabelling of the high level's goals ("future"
# strategy, 80% of each batch), segment rewards recomputed exactly.
defaults:
  - /algorithm: has        # algorithm: has, with its own sections at their defaults
variant_name: has_her
her:
  enabled: true
# The time limit's cut segment is dropped, as in every variant (scheduler.cut_segments): it
# ends its episode in the relabelling buffer and is not stored.
