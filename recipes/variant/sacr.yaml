# @package _global_
# SACR (Fig. 4): flat SAC with each action repeated k = 3 env steps (rewards summed).
defaults:
  - /algorithm: sac        # algorithm: sac (no sections of its own)
variant_name: sacr
action_repeat: 3
