seed: 0
algorithm: has
action_repeat: 1
action_repeat_past_end: true
action_repeat_cut: keep
resume: null
env:
  task: FetchReach
  num_envs: 1
  reward: goal
  max_episode_steps: null
collector:
  total_frames: 10000
  frames_per_batch: 50
  warmup_frames: 1000
  kind: single
  workers: 1
  ray_address: null
replay_buffer:
  size: 200000
  batch_size: 256
optim:
  lr: 0.0003
  low_updates_per_frame: 0.5
  high_updates_per_frame: 0.25
  discriminator_updates_per_frame: 0.25
  alpha_init: 0.1
  alpha_min_high: null
  target_entropy: null
  gamma_high: 0.99
  gamma_low: 0.99
  tau: 0.005
network:
  hidden:
  - 256
  - 256
scheduler:
  option_dim: 3
  k: 3
  termination: adaptive
  discrete: false
  eta: 1.0
  ell: 0.8
  incentive_sign: 1
  incentive_in_target: true
  beta_temperature: 1.0
  beta_scale: q_gap
  xi: 0.01
  max_option_length: null
  cut_segments: drop
low_level:
  input: state
  action_scale: 0.5
  alpha: null
  skills: learned
discriminator:
  input: displacement
  learn_std: true
  homogeneous: false
her:
  enabled: true
  ratio: null
  relabels_per_transition: null
  strategy: future
  low_level: false
hiro:
  c: 10
  subgoal_space: auto
  subgoal_scale: 0.15
  correction: true
  candidates: 10
  actor_lr: 0.0001
  critic_lr: 0.001
  critic_weight_decay: 0.0001
  gamma_low: 0.95
  gamma_high: 0.99
  policy_noise: 0.2
  noise_clip: 0.5
  exploration_low: 0.1
  exploration_high: 0.1
  adjacency: false
  adjacency_lambda: 20.0
  margin_pos: 1.0
  margin_neg: 1.2
  adjacency_resolution: 0.02
  adjacency_interval: 5000
  adjacency_updates: 500
  adjacency_batch: 64
  adjacency_lr: 0.0002
  adjacency_hidden: 128
  adjacency_embedding: 32
moc:
  num_options: 2
  horizon: 2048
  epochs: 10
  minibatch_size: 64
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  critic_coeff: 1.0
  option_entropy_coeff: 0.01
  gamma: 0.99
  gae_lambda: 0.95
  lr: 8.0e-05
  termination_lr: 8.0e-05
  option_policy_lr: 8.0e-05
  adam_eps: 1.0e-05
  eta: 0.9
  eta_sampling: bernoulli
  normalize_advantage: true
  log_std_init: 0.0
adinfo:
  num_options: 4
  option_interval: 3
  mi_weight: 0.1
  marginal_weight: 4.0
  perturbation_weight: 1.0
  perturbation_scale: 0.04
  reconstruction_weight: 1.0
  exploration_noise: 0.2
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2
  actor_lr: 0.001
  critic_lr: 0.001
  option_lr: 0.001
  gamma: 0.99
  option_window: 5000
checkpoint:
  interval: 50
eval:
  interval: 20
  episodes: 20
  envs: 1
  switch: sample
logger:
  backends:
  - csv
  - wandb
  wandb_mode: offline
  project: torchrl_has
  exp_name: null
variant_name: has_her
