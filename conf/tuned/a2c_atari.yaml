# @package _global_
# rl-baselines3-zoo's A2C for Atari on the standard setup (env=atari; rewards clipped in the loss
# only): Nature CNN with one trunk for policy and value, 16 envs x 5 steps, RMSprop lr 7e-4
# (alpha 0.99, eps 1e-5), gamma 0.99, no GAE (lambda 1: n-step returns), entropy 0.01, value
# 0.25, grad norm 0.5. rl-zoo's A2C scores 17.3 on Pong after 10M agent steps.
network:
  name: nature_cnn
  hidden: 512
  shared_trunk: true
head:
  name: categorical
optim:
  name: rmsprop
  lr: 0.0007
  alpha: 0.99
  eps: 1.0e-05
  max_grad_norm: 0.5
algo:
  gamma: 0.99
  lmbda: 1.0
  entropy_coeff: 0.01
  critic_coeff: 0.25
collector:
  steps_per_env: 5
env:
  num_envs: 16
total_frames: 2500000      # agent steps (10M emulator frames)
eval:
  interval_frames: 100000
  episodes: 10
  max_steps: 27000         # 108k emulator frames: a whole game
  stop_when_solved: true
checkpoint:
  interval_frames: 100000
