# @package _global_
# HIDIO baseline: static scheduling with HIDIO's discriminator input (s', a).
variant_name: hidio
scheduler:
  termination: always
  beta_scale: none          # no beta to scale: every decision switches
discriminator:
  input: state_action
