# @package _global_
# Flat PPO, the control of MOC: MOC's PPO learner and settings (moc:) with one policy and no
# options, TorchRL's ClipPPOLoss and GAE. PPO has no warm-up: every collected step is in a batch.
defaults:
  - /algorithm: ppo        # algorithm: ppo, with MOC's section (moc:) at its defaults
variant_name: ppo
collector:
  warmup_frames: 0
