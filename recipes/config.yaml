# HAS training run. Every value can be overridden on the command line, e.g.
#   python recipes/train.py env.task=PointMass collector.total_frames=4000 seed=1
# Parametric ablations are overrides: scheduler.option_dim=2, scheduler.k=5.
# Defaults mirror torchrl_has.train.TrainConfig / torchrl_has.agents.has.HASConfig
# (tests/test_docs.py::test_recipe_config_matches_dataclass_defaults keeps the two in step).
defaults:
  - _self_
  - variant: has_her        # has_her (the default: learns FetchReach within minutes) | has | has_incentive | has_dynamic | hidio | has_static | has_co | sac | sacr
                            # the subgoal baselines: hiro | hrac; discrete options: moc | adinfo
                            # beyond the paper: has_her | sac_her (hindsight relabelling)
                            # controls: has_fixed (HAS over fixed, non-learned skills)

seed: 0
algorithm: has              # has | sac | hiro | moc | adinfo (set by the variant)
action_repeat: 1            # SACR's k (set by the variant)
resume: null                # a run directory: continue that run from its checkpoint

env:
  task: FetchReach          # FetchReach | FetchPush | FetchPickAndPlace | FetchSlide | PointMass | PointMassFar
                            # | PointMaze_UMaze (torchrl_has.envs.TASKS)
  num_envs: 1               # per collector worker
  reward: goal              # goal (sparse goal reward, the first reading) | contact (also 0 where the object
                            # moves: Sec. 4.1 read literally; object tasks, no her)
  max_episode_steps: null   # time limit in env steps (null: the task's, 50 on Fetch); 51 gives k=3
                            # whole segments, as sacr's last repeated action does

collector:
  total_frames: 10000       # env steps of training; also T of the interruption incentive (Eq. 8)
  frames_per_batch: 50
  warmup_frames: 1000       # env steps collected before the first update
  kind: single              # single (this process) | multi_sync | multi_async (worker processes) | ray
  workers: 1                # worker processes (Ray actors) of the other kinds, each with env.num_envs envs
  ray_address: null         # kind=ray: null starts a local Ray for the run; auto joins this machine's cluster

replay_buffer:
  size: 200000              # low-level capacity in env steps (the high level keeps size // k);
                            # a 2-core CPU collects ~50k env steps an hour
  batch_size: 256

optim:
  lr: 3.0e-4
  low_updates_per_frame: 0.5
  high_updates_per_frame: 0.25
  discriminator_updates_per_frame: 0.25
  alpha_init: 0.1           # with the -0.1 step reward, SAC's usual 1.0 would swamp the reward
  target_entropy: null      # flat SAC's entropy target (null: TorchRL's -dim(A))
  gamma_high: 0.99          # per decision
  gamma_low: 0.99           # per env step
  tau: 0.005

network:
  hidden: [256, 256]

scheduler:
  option_dim: 3             # n (number of options N when discrete); 3 = the gripper's motion on Fetch
  k: 3                      # intra-option step
  termination: adaptive     # adaptive (HAS) | always (static, HIDIO-like) | learned (HAS-CO)
  discrete: false
  eta: 1.0                  # interruption incentive size (the first reading of "a smaller value": 0.1)
  ell: 0.8                  # its duration as a fraction of training (the paper's: 0.4)
  incentive_sign: 1         # +1: switch more early on; -1: the printed sign of Eq. 8 (the paper's)
  incentive_in_target: true   # the Eq. 6 target's beta has the incentive too (the acting beta); false: the first reading
  beta_temperature: 1.0     # tau of Eq. 4: beta = sigmoid((Q+ - Q-) / tau)
  beta_scale: q_gap         # q_gap (gap / running mean |gap|: scale-free) | none (the paper's Eq. 4 at tau 1)
  xi: 0.01                  # HAS-CO termination margin
  cut_segments: drop        # the last segment when the time limit is no multiple of k (50 at k=3: 2
                            # steps): drop (not stored) | keep (a high-level transition, the paper)

low_level:
  input: state              # state (goal-free skills) | observation (state ++ goal)
  action_scale: 0.5         # the intra-option policy acts in this fraction of the action box
  alpha: null               # null: entropy coefficient tuned (from optim.alpha_init); a number: fixed
  skills: learned           # learned (HAS) | fixed: no learned skills, the option is the action's
                            # command (a control: the high level alone learns; option_dim <= action size)

discriminator:
  input: displacement       # displacement (s' - s at the option's start: anchored skills)
                            # | state_difference (s' - s) | state (s') | state_action (s', a)
  learn_std: true

her:                        # hindsight goal relabelling; off for the paper's variants
  enabled: false            # flat SAC's buffer, or HAS's high level (the env-reward level)
  ratio: null               # share of each sampled batch relabelled (null: 0.8)
  strategy: future          # future | final | episode | random

hiro:                       # HIRO and HRAC (algorithm: hiro; the variants hiro, hrac)
  c: 10                     # a subgoal every c env steps (the original's 10)
  subgoal_space: auto       # auto (gripper on FetchReach, gripper + object with an object) | gripper | gripper_object
  subgoal_scale: 0.15       # half-width of the relative subgoal box per coordinate (metres on Fetch)
  correction: true          # HIRO's off-policy correction of stored subgoals
  candidates: 10            # the original, s_(t+c) - s_t, and 8 draws around it
  actor_lr: 1.0e-4          # the authors' Adam rates and critic weight decay
  critic_lr: 1.0e-3
  critic_weight_decay: 1.0e-4
  gamma_low: 0.95           # per env step (the authors' controller discount)
  gamma_high: 0.99          # per subgoal
  policy_noise: 0.2         # TD3's target smoothing, in units of each level's box
  noise_clip: 0.5
  exploration_low: 0.1      # Gaussian action noise, fraction of the action box's half-width
  exploration_high: 0.1     # Gaussian subgoal noise, fraction of the subgoal box
  adjacency: false          # HRAC: the k-step adjacency network and its penalty (variant hrac)
  adjacency_lambda: 20.0    # the penalty's weight (the authors' 20)
  margin_pos: 1.0           # contrastive margins; the penalty's eps_k is their mean
  margin_neg: 1.2
  adjacency_resolution: 0.02  # grid cell a visited state is rounded to (metres on Fetch)
  adjacency_interval: 5000  # env steps between trainings of psi (the authors: 50k, past a 30k budget)
  adjacency_updates: 500    # minibatch steps per training ...
  adjacency_batch: 64       # ... of this many pairs of visited cells
  adjacency_lr: 2.0e-4
  adjacency_hidden: 128
  adjacency_embedding: 32

moc:                        # MOC (algorithm: moc; variant moc): the authors' PPO option-critic, multi-updates
  num_options: 2            # the authors' continuous default
  horizon: 2048             # env steps per PPO batch (a collected batch is never split)
  epochs: 10                # passes per option over each batch
  minibatch_size: 64
  clip_epsilon: 0.2
  entropy_coeff: 0.0        # intra-option policies
  critic_coeff: 1.0
  option_entropy_coeff: 0.01  # policy over options
  gamma: 0.99
  gae_lambda: 0.95
  lr: 8.0e-5                # intra-option policies and option values (the authors' launch line)
  termination_lr: 8.0e-5
  option_policy_lr: 8.0e-5
  adam_eps: 1.0e-5
  eta: 0.9                  # weight of the other options' share in each update (the authors' launch line)
  normalize_advantage: true
  log_std_init: 0.0

adinfo:                     # adInfoHRL (algorithm: adinfo; variant adinfo): the authors' TD3 + option network
  num_options: 4            # the authors' --option-num
  option_interval: 3        # the gating picks an option every 3 steps (--temporal-num)
  mi_weight: 0.1            # lambda of the mutual-information term
  marginal_weight: 4.0      # c_ent: weight of the options' marginal entropy
  perturbation_weight: 1.0  # c_reg: the perturbation ("VAT") term
  perturbation_scale: 0.04
  reconstruction_weight: 1.0  # the authors' decoder loss (not in the paper)
  exploration_noise: 0.2    # Gaussian action noise, fraction of the box's half-width
  policy_noise: 0.2         # TD3's target smoothing
  noise_clip: 0.5
  policy_delay: 2           # actors and targets every 2nd critic update
  actor_lr: 1.0e-3
  critic_lr: 1.0e-3
  option_lr: 1.0e-3
  gamma: 0.99
  option_window: 5000       # the option network learns from the last 5000 env steps

checkpoint:
  interval: 50              # collector iterations between checkpoints (0: only at the end / on stop)

eval:
  interval: 20              # collector iterations between evaluations
  episodes: 20
  envs: 1
  switch: sample            # sample (switch with probability beta) | greedy (iff beta > 0.5)

logger:
  backends: [csv, wandb]    # any of csv, wandb
  wandb_mode: offline       # offline by default: no server or account needed; "online" to sync
  project: torchrl_has
  exp_name: null            # default: <variant>_<task>_s<seed>

hydra:
  run:
    dir: runs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${variant_name}_${env.task}_s${seed}
  sweep:
    dir: runs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${variant_name}_${env.task}_s${seed}
