# @package _global_
# A control beyond the paper: HAS without the layer of learned skills. The option is the
# gripper's displacement command, held while the option is kept (FixedSkill), in the whole
# action box as flat SAC's (sacr holds each action k = 3 steps; this keeps or switches it
# with the adaptive scheduler). Only the high level learns.
defaults:
  - /algorithm: has        # algorithm: has, with its own sections at their defaults
variant_name: has_fixed
low_level:
  skills: fixed
  action_scale: 1.0
