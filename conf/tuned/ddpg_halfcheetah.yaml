# @package _global_
# DDPG on HalfCheetah-v5: CleanRL's ddpg_continuous_action (algo=ddpg's defaults: Adam 3e-4,
# batch 256, tau 0.005, Gaussian noise 0.1, 25k random steps, ReLU 256-256) on one env, 1M steps.
# CleanRL: 10,374 +- 157 at 1M on v4; Tianshou 11,719 +- 466; the TD3 paper's DDPG 8,577.
# tests/app/test_recipes.py checks each field against a table of CleanRL's values.
# Deliberate differences:
# - env.id: HalfCheetah-v5 (CleanRL's runs are on -v4).
env:
  num_envs: 1
total_frames: 1000000
eval:
  interval_frames: 20000
  episodes: 5
  stop_when_solved: false
checkpoint:
  interval_frames: 100000
