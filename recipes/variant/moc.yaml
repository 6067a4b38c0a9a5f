# @package _global_
# MOC (Klissarov & Precup 2021): option-critic whose every option learns from every step,
# weighted by the chance it produced it; the authors' continuous learner, PPO (moc: settings).
# PPO has no warm-up: every collected step is in a batch.
defaults:
  - /algorithm: moc        # algorithm: moc, with its own sections at their defaults
variant_name: moc
collector:
  warmup_frames: 0
