# @package _global_
# Beyond the paper: HAS with hindsight relabelling of the high level's goals ("future"
# strategy, 80% of each batch), segment rewards recomputed exactly.
variant_name: has_her
her:
  enabled: true
scheduler:
  cut_segments: keep        # the relabelling buffer needs each episode's last transition (its done flag)
