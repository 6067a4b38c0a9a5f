# HAS training run. The settings are the dataclasses of torchrl_has.train.TrainConfig and the
# recipe's RecipeConfig (recipes/utils.py), registered with hydra: `settings` holds every
# shared section at its default, and each variant loads its algorithm's own sections
# (group `algorithm`: HAS's scheduler / low_level / discriminator, hiro, moc, adinfo).
# Every value can be overridden on the command line, e.g.
#   python recipes/train.py env.task=PointMass collector.total_frames=4000 seed=1
# Parametric ablations are overrides: scheduler.option_dim=2, scheduler.k=5.
# `python recipes/train.py --cfg job` prints every setting of a run with its value.
defaults:
  - settings
  - _self_
  - variant: has_her        # has_her (the default: learns FetchReach within minutes) | has | has_incentive | has_dynamic | hidio | has_static | has_co | sac | sacr
                            # the subgoal baselines: hiro | hrac; discrete options: moc | adinfo; MOC's control: ppo
                            # beyond the paper: has_her | sac_her (hindsight relabelling)
                            # controls: has_fixed (HAS over fixed, non-learned skills)
                            # the paper read literally: has_paper

hydra:
  run:
    dir: runs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${variant_name}_${env.task}_s${seed}
  sweep:
    dir: runs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${variant_name}_${env.task}_s${seed}
