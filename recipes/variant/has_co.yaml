# @package _global_
# HAS-CO (Fig. 5): discrete options (one-hot over option_dim), switch from a termination
# network trained by the option-critic / A2OC advantage loss.
defaults:
  - /algorithm: has        # algorithm: has, with its own sections at their defaults
variant_name: has_co
scheduler:
  discrete: true
  termination: learned
  option_dim: 6             # N = 6 discrete options
discriminator:
  input: state_difference   # anchored skills need a critic of (s, o, displacement), not Q(s, .)
