# @package _global_
# Beyond the paper: HAS with hindsight relabelling of the high level's goals ("future"
# strategy, 80% of each batch), segment rewards recomputed exactly.
variant_name: has_her
her:
  enabled: true
scheduler:
  cut_segments: keep        # the make-train figures' setting; drop (the default) relabels too: the
                            # cut segment ends its episode in the buffer and is not stored
