# @package _global_
# Stable-Baselines3's A2C defaults on CartPole-v1 (rl-zoo: 8 envs): n_steps 5, RMSprop lr 7e-4
# (alpha 0.99, eps 1e-5), gamma 0.99, gae_lambda 1, ent 0, vf 0.5, max_grad_norm 0.5: the
# algo config's defaults already; here the env count and the budget
env:
  num_envs: 8
total_frames: 500000
eval:
  interval_frames: 10000
