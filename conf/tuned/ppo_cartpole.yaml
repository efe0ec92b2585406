# @package _global_
# rl-baselines3-zoo's tuned PPO for CartPole-v1: 8 envs, n_steps 32, batch 256, 20 epochs,
# gamma 0.98, gae_lambda 0.8, lr 1e-3 annealed linearly, clip 0.2, ent 0 (rl-zoo anneals the clip
# range too, lin_0.2: held constant here, there is no clip schedule); vf 0.5 and max_grad_norm 0.5
# are SB3's defaults. Measured (benchmarks/learning.py ppo_cartpole, evaluation every 2048 frames,
# total_frames 100k as rl-zoo's n_timesteps, so the same lr schedule): 500 first reached at a
# median 16384 frames over seeds 0-4 (10240-20480)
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
