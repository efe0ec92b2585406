# @package _global_
# A2C on InvertedPendulum-v5: rl-baselines3-zoo's MuJoCo A2C recipe (hyperparams/a2c.yml,
# &mujoco-defaults): Stable-Baselines3's A2C defaults (conf/algo/a2c.yaml: RMSprop lr 7e-4,
# n_steps 5, gamma 0.99, gae_lambda 1, ent 0, vf 0.5, max_grad_norm 0.5; MlpPolicy 64-64 tanh,
# log_std_init 0 = head.init_sigma 1) with `normalize: true`, i.e. VecNormalize on observations
# and rewards (reward scaling with the return discount = gamma).
# The env count stays at 8 (SB3/rl-zoo's A2C count for the classic-control envs; rl-zoo's MuJoCo
# entries run 1): measured with benchmarks/learning.py (5 seeds, evaluation every 5000 frames),
# both reach 1000 at 10k frames on every seed (8k with evaluations every 1000 frames), 8 envs in
# about a third of the wall time.
# Without the normalisation the same A2C needs a median 50k frames (35k-65k).
env:
  num_envs: 8
  normalize_observations: true   # SB3's VecNormalize (rl-zoo: normalize: true), clip_obs 10
  normalize_rewards: true
  reward_norm_gamma: 0.99        # = algo.gamma
total_frames: 100000
eval:
  interval_frames: 5000
