# @package _global_
# Karpathy's "Pong from Pixels" recipe
algo:
  gamma: 0.99
  reset_on_reward: true
  baseline: none
  standardize: true
collector:
  episodes_per_batch: 10
  frames_per_batch: 2048
total_frames: 20000000
eval:
  interval_frames: 500000
  episodes: 4
  max_steps: 20000
  stop_when_solved: false
checkpoint:
  interval_frames: 200000
