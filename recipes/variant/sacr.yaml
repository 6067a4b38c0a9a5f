# @package _global_
# SACR (Fig. 4): flat SAC with each action repeated k = 3 env steps (rewards summed).
variant_name: sacr
algorithm: sac
action_repeat: 3
