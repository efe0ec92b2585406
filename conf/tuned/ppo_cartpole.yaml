# @package _global_
# rl-baselines3-zoo's tuned PPO for CartPole-v1 (hyperparams/ppo.yml; tests/app/test_recipes.py
# checks each field): 8 envs, n_steps 32, batch 256, 20 epochs, gamma 0.98, gae_lambda 0.8, lr 1e-3
# annealed linearly over the 1e5 steps, clip 0.2, ent 0; SB3's PPO defaults for the rest: vf 0.5 x
# MSE, max_grad_norm 0.5, advantages normalised per minibatch, no value clipping, Adam eps 1e-5,
# MlpPolicy: separate 64-64 tanh actor and critic, orthogonal init (ortho_init).
# Deliberate differences:
# - algo.clip_epsilon: rl-zoo anneals the clip range too (lin_0.2); held at 0.2 here (no clip schedule);
# - the lr schedule's timing: the first batch trains at the full rate (CleanRL's rule); SB3 updates
#   its progress before training, so each of its updates runs one batch (256 frames) further down.
# Measured (benchmarks/learning.py ppo_cartpole, evaluation every 2048 frames, 2026-12-20, AMD EPYC,
# one pinned core): 500 first reached at a median 18432 frames over seeds 0-4 (8192-20480).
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
network:
  init: orthogonal
optim:
  lr: 0.001
  eps: 1.0e-05
  anneal_lr: true
  max_grad_norm: 0.5
total_frames: 100000
eval:
  interval_frames: 2048
