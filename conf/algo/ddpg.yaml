# @package _global_
# DDPG (deterministic policy gradient from a replay buffer, target networks, Polyak averaging):
# pg_modules.objectives.DPGLoss in the off-policy trainer (pg_modules.app.trainers.OffPolicyTrainer).
# Defaults are CleanRL's ddpg_continuous_action: Adam lr 3e-4 for actor and critic, batch 256,
# tau 0.005, gamma 0.99, Gaussian noise 0.1 (x the action half-range), buffer 1e6, 25k uniform
# random steps before learning, one critic update per env step and one actor and target update
# every 2nd (policy_frequency), ReLU 256-256 networks, target actor and critic. Each env's
# recipe is in conf/tuned/ddpg_<env>.yaml (one env, and rl-zoo's Pendulum).
defaults:
  - override /optim: adam       # CleanRL's; optim=<other> on the command line wins
algo:
  name: ddpg
  gamma: 0.99                # discount of the TD(0) target r + gamma (1 - terminated) Q'(s', mu'(s'))
  tau: 0.005                 # Polyak averaging of the target networks after every update, in (0, 1]
  loss_function: l2          # critic regression: l2 | l1 | smooth_l1
  delay_actor: true          # target actor mu' (the DDPG paper's; TorchRL's DDPGLoss defaults to false)
  delay_value: true          # target critic Q'
  actor_lr: null             # the actor's learning rate; null: optim.lr (the critic's)
  batch_size: 256            # transitions per update, sampled uniformly from the buffer
  buffer_size: 1000000       # replay buffer capacity (transitions; the oldest are overwritten)
  buffer_storage: memory     # memory (TorchRL LazyTensorStorage) | disk (LazyMemmapStorage)
  buffer_dir: null           # buffer_storage=disk: the memory-mapped files' folder; null: a temporary one
  save_buffer: true          # save the buffer with each checkpoint (<run>/replay_buffer/, with each file's size and checksums): a resume goes on with it
  buffer_on_resume: verify   # a saved buffer that is missing, truncated, changed or unreadable: verify (refuse the resume in one line) | refill (go on with an empty buffer, learning_starts transitions before updating again)
  init_random_frames: 25000  # uniform random actions for the first frames of the run
  learning_starts: 25000     # updates start after the buffer holds this many transitions (< buffer_size)
  updates_per_frame: 1.0     # critic updates per collected frame once learning (the update-to-data ratio)
  policy_frequency: 2        # CleanRL's order: critic step, then every 2nd update the actor through the updated critic and the targets; null: one joint step of both losses and the targets every update
  noise: gaussian            # exploration noise on mu(s): gaussian | ou (Ornstein-Uhlenbeck) | none
  noise_sigma: 0.1           # its scale, in units of the action half-range
  noise_sigma_end: null      # annealed linearly to this (null: constant) ...
  noise_annealing_frames: 0  # ... over this many frames
  ou_theta: 0.15             # noise=ou: mean reversion
  ou_dt: 0.01                # noise=ou: time step
collector:
  mode: steps
  steps_per_env: 1           # env.num_envs x 1 frames per batch, then their updates
network:
  hidden: [256, 256]
  activation: relu
  shared_trunk: false        # DDPG trains two networks
optim:
  lr: 0.0003
eval:
  interval_frames: 10000
