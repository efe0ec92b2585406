# @package _global_
# rl-baselines3-zoo's A2C for Atari (hyperparams/a2c.yml `atari`, SB3's A2C defaults for the rest;
# tests/app/test_recipes.py checks each field): SB3's AtariWrapper on *NoFrameskip-v4 (no sticky
# actions, noop 30, frame skip 4 with the max of the last two frames, episodic life, fire reset,
# rewards clipped: in the loss here, logs and evaluation see the raw score; 84x84 grey), 4 frames
# stacked, CnnPolicy (Nature CNN, one trunk for policy and value, orthogonal init), 16 envs x 5
# steps, lr 7e-4, gamma 0.99, no GAE (lambda 1: n-step returns), entropy 0.01, value 0.25 x MSE,
# grad norm 0.5. rl-zoo's A2C scores 17.3 on Pong after 10M agent steps.
# Deliberate differences:
# - optim.name: rmsprop, PyTorch's RMSprop (alpha 0.99, eps 1e-5); rl-zoo's Atari entry asks for SB3's
#   RMSpropTFLike (eps inside the square root, squared-gradient average started at 1, not 0);
# - total_frames: 2.5M agent steps (10M emulator frames); rl-zoo runs 1e7 agent steps;
# - frames are greyed and resized by the ALE's native vector env (C++), SB3's with cv2: pixels may
#   differ by rounding.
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
  repeat_action_probability: 0.0   # *NoFrameskip-v4: no sticky actions (ALE v5's 0.25 otherwise)
total_frames: 2500000      # agent steps (10M emulator frames)
eval:
  interval_frames: 100000
  episodes: 10
  max_steps: 27000         # 108k emulator frames: a whole game
  stop_when_solved: true
checkpoint:
  interval_frames: 100000
