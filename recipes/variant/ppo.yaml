# @package _global_
# Flat PPO, the control of MOC: MOC's PPO learner and settings (moc:) with one policy and no
# options, TorchRL's ClipPPOLoss and GAE. PPO has no warm-up: every collected step is in a batch.
variant_name: ppo
algorithm: ppo
collector:
  warmup_frames: 0
