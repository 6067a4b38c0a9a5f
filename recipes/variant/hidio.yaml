# @package _global_
# HIDIO baseline: static scheduling with HIDIO's discriminator input (s', a).
variant_name: hidio
scheduler:
  termination: always
discriminator:
  input: state_action
