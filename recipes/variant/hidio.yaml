# @package _global_
# HIDIO baseline: static scheduling with HIDIO's discriminator input (s', a).
defaults:
  - /algorithm: has        # algorithm: has, with its own sections at their defaults
variant_name: hidio
scheduler:
  termination: always
discriminator:
  input: state_action
