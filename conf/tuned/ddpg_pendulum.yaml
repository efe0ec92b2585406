# @package _global_
# rl-baselines3-zoo's DDPG for Pendulum-v1 (hyperparams/ddpg.yml): gamma 0.98, buffer 2e5,
# 10k random steps (learning_starts), Gaussian noise 0.1, lr 1e-3, ReLU 400-300, 20k steps,
# one env; batch 256, tau 0.005, one update per step (critic, then actor through the updated
# critic, then the targets) are SB3's DDPG defaults.
# rl-zoo's benchmark: -152 +- 94 at 20k steps. tests/app/test_recipes.py checks each field.
# Deliberate differences:
# - algo.updates_per_frame: one update after every env step; rl-zoo's train_freq [1, "episode"]
#   with gradient_steps -1 takes the same number of updates in one go at each episode's end.
env:
  num_envs: 1
algo:
  gamma: 0.98
  buffer_size: 200000
  init_random_frames: 10000
  learning_starts: 10000
  policy_frequency: 1      # SB3's DDPG (its TD3 with policy_delay 1): the actor after every critic step
network:
  hidden: [400, 300]
optim:
  lr: 0.001
total_frames: 20000
eval:
  interval_frames: 2000
  stop_when_solved: false
