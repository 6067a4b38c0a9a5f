# @package _global_
# Beyond the paper: flat SAC with hindsight relabelling (TorchRL's HERReplayBuffer,
# "future" strategy, 80% of each batch).
defaults:
  - /algorithm: sac        # algorithm: sac (no sections of its own)
variant_name: sac_her
her:
  enabled: true
