# @package _global_
# Beyond the paper: flat SAC with hindsight relabelling (TorchRL's HERReplayBuffer,
# "future" strategy, 80% of each batch).
variant_name: sac_her
algorithm: sac
her:
  enabled: true
