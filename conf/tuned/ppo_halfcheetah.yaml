# @package _global_
# rl-baselines3-zoo's tuned PPO for HalfCheetah: 1 env, n_steps 512, batch 64, 20 epochs,
# gamma 0.98, gae_lambda 0.92, lr 2.06e-5, clip 0.1, ent 4e-4, vf 0.58, max_grad_norm 0.8,
# log_std_init -2, ReLU 256-256 (separate actor and critic), ortho_init False (PyTorch's init),
# VecNormalize (observations and rewards, clip 10); SB3's PPO defaults: Adam eps 1e-5, advantages
# normalised per minibatch, no value clipping (tests/app/test_recipes.py checks each field).
# Deliberate differences:
# - env.id: HalfCheetah-v5 (rl-zoo's entry is HalfCheetah-v3, which gymnasium 1.x no longer has);
# - head.clip: actions outside the bounds are scored by the Gaussian's tail mass (ClippedNormal);
#   SB3 scores the unclipped sample and clips only what the env receives.
env:
  num_envs: 1
  normalize_observations: true   # SB3's VecNormalize (rl-zoo: normalize: true)
  normalize_rewards: true
  reward_norm_gamma: 0.98
collector:
  steps_per_env: 512
network:
  hidden: [256, 256]
  activation: relu
head:
  sigma: learned
  init_sigma: 0.1353352832366127   # exp(-2)
algo:
  gamma: 0.98
  lmbda: 0.92
  epochs: 20
  minibatch_size: 64
  clip_epsilon: 0.1
  entropy_coeff: 0.000401762
  critic_coeff: 0.58096
  loss_critic_type: l2
optim:
  lr: 2.0633e-05
  eps: 1.0e-05
  max_grad_norm: 0.8
total_frames: 1000000
eval:
  interval_frames: 50000
  episodes: 5
  stop_when_solved: false
