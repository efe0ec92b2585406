# @package _global_
# DDPG on InvertedPendulum-v5: CleanRL's ddpg_continuous_action (algo=ddpg's defaults) on one env;
# tests/app/test_recipes.py checks each field against a table of CleanRL's values.
# Deliberate differences:
# - algo.learning_starts: 10k (CleanRL: 25k), a shorter random start for the short budget;
# - algo.init_random_frames: 10k uniform random steps, the same;
# - total_frames: 100k (CleanRL: 1M), the env is solved long before;
# - env.id: InvertedPendulum-v5 (CleanRL's runs are on -v4).
env:
  num_envs: 1
algo:
  init_random_frames: 10000
  learning_starts: 10000
total_frames: 100000
eval:
  interval_frames: 5000
