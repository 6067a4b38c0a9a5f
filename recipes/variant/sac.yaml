# @package _global_
# Flat SAC (Fig. 4), TorchRL's SACLoss on the env's actions.
defaults:
  - /algorithm: sac        # algorithm: sac (no sections of its own)
variant_name: sac
