# @package _global_
# A2C on InvertedPendulum-v5: rl-baselines3-zoo's MuJoCo A2C defaults (hyperparams/a2c.yml,
# &mujoco-defaults, the family's shared entry; rl-zoo's A2C has no InvertedPendulum entry of its
# own): Stable-Baselines3's A2C defaults (conf/algo/a2c.yaml: RMSprop lr 7e-4,
# n_steps 5, gamma 0.99, gae_lambda 1, ent 0, vf 0.5, max_grad_norm 0.5; MlpPolicy 64-64 tanh,
# log_std_init 0 = head.init_sigma 1) with `normalize: true`, i.e. VecNormalize on observations
# and rewards (reward scaling with the return discount = gamma).
# SB3's MlpPolicy init: orthogonal (ortho_init). tests/app/test_recipes.py checks each field.
# Deliberate differences:
# - env.num_envs: 8 (SB3/rl-zoo's A2C count for the classic-control envs; rl-zoo's MuJoCo entries
#   run 1), 8 envs to use the vectorised env: measured with benchmarks/learning.py (5 seeds,
#   evaluation every 5000 frames, 2026-12-20, AMD EPYC, one pinned core), 1000 is reached at a
#   median 15k frames (10k-15k);
# - total_frames: 100k (rl-zoo's mujoco-defaults: 1e6), the env is solved long before;
# - env.id: InvertedPendulum-v5 (rl-zoo's MuJoCo entries: -v3 ids, gone from gymnasium 1.x);
# - head.clip: actions outside the bounds are scored by the Gaussian's tail mass (ClippedNormal);
#   SB3 scores the unclipped sample and clips only what the env receives.
network:
  init: orthogonal
env:
  num_envs: 8
  normalize_observations: true   # SB3's VecNormalize (rl-zoo: normalize: true), clip_obs 10
  normalize_rewards: true
  reward_norm_gamma: 0.99        # = algo.gamma
total_frames: 100000
eval:
  interval_frames: 5000
