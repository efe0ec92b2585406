# @package _global_
# rl-baselines3-zoo's tuned PPO for CartPole-v1: 8 envs, n_steps 32, batch 256, 20 epochs,
# gamma 0.98, gae_lambda 0.8, lr 1e-3 annealed linearly, clip 0.2, ent 0
env:
  num_envs: 8
collector:
  steps_per_env: 32
algo:
  gamma: 0.98
  lmbda: 0.8
  epochs: 20
  minibatch_size: 256
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  critic_coeff: 0.5
optim:
  lr: 0.001
  anneal_lr: true
  max_grad_norm: 0.5
total_frames: 100000
eval:
  interval_frames: 2048
