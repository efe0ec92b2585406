# @package _global_
# Stable-Baselines3's A2C defaults on CartPole-v1 with rl-baselines3-zoo's CartPole entry
# (hyperparams/a2c.yml: n_envs 8, n_timesteps 5e5, ent_coef 0; tests/app/test_recipes.py checks each
# field against a table of SB3's values): n_steps 5, RMSprop lr 7e-4 (alpha 0.99, eps 1e-5), gamma
# 0.99, gae_lambda 1, ent 0, vf 0.5 x MSE, max_grad_norm 0.5, no advantage normalisation (the
# algo config's defaults), MlpPolicy: separate 64-64 tanh actor and critic with SB3's orthogonal
# init (ortho_init: gain sqrt 2, policy output 0.01, value output 1).
# Deliberate differences: none (the evaluation is ours: 10 deterministic episodes every 10k frames).
network:
  init: orthogonal
env:
  num_envs: 8
total_frames: 500000
eval:
  interval_frames: 10000
