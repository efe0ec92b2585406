# @package _global_
# DDPG on InvertedPendulum-v5: CleanRL's settings (algo=ddpg's defaults) on one env, with a
# shorter uniform random start (10k steps) for the 100k budget.
env:
  num_envs: 1
algo:
  init_random_frames: 10000
  learning_starts: 10000
total_frames: 100000
eval:
  interval_frames: 5000
