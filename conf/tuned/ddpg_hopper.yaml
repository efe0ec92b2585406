# @package _global_
# DDPG on Hopper-v5: CleanRL's ddpg_continuous_action (algo=ddpg's defaults) on one env, 1M steps
# (CleanRL: 1,577 +- 819 on v4; Tianshou 2,197 +- 972).
# tests/app/test_recipes.py checks each field against a table of CleanRL's values.
# Deliberate differences:
# - env.id: Hopper-v5 (CleanRL's runs are on -v4).
env:
  num_envs: 1
total_frames: 1000000
eval:
  interval_frames: 20000
  episodes: 5
checkpoint:
  interval_frames: 100000
