# @package _global_
# adInfoHRL (Osa et al. 2019): TD3 with one deterministic policy per option, a gating
# softmax over their Q values every 3 steps, and an option network q(o|s,a) trained by
# advantage-weighted mutual information. Updates: the critic every env step (the actors
# every 2nd); the option network 0.16 per step, which at batch 256 draws the authors'
# 40 samples per env step (4000 batches of 50 every 5000 steps).
defaults:
  - /algorithm: adinfo        # algorithm: adinfo, with its own sections at their defaults
variant_name: adinfo
optim:
  low_updates_per_frame: 1.0
  high_updates_per_frame: 0.16
