# @package _global_
# Flat SAC (Fig. 4), TorchRL's SACLoss on the env's actions.
variant_name: sac
algorithm: sac
