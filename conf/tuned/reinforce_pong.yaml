# @package _global_
# Karpathy's "Pong from Pixels" recipe (pg-pong.py, 2016; tests/app/test_recipes.py checks each
# field): REINFORCE on 80x80 difference frames (env=pong), 6400-200-1 ReLU net, the probability of
# UP as a Bernoulli over UP/DOWN, gamma 0.99 with the return restarted at every point, returns
# standardised, no baseline, an update every 10 episodes, RMSprop lr 1e-4 (decay 0.99, eps 1e-5).
# Deliberate differences:
# - algo.standardize: over the batch's 10 episodes together; pg-pong.py standardises each
#   episode's returns on its own before adding its gradient to the batch's;
# - env.id: ALE/Pong-v5, frame skip 4 with sticky actions 0.25; Karpathy's Pong-v0 draws a frame
#   skip of 2-4 each step (also sticky 0.25);
# - total_frames: 20M agent steps; pg-pong.py runs until stopped (its blog post: ~8,000 episodes);
# - the loss is the mean over the batch's steps, pg-pong.py's gradient the sum (RMSprop divides
#   the scale out, up to its eps); the hidden layer keeps a bias (starting at zero);
# - collector.frames_per_batch: ours (env steps the collector takes between checks for finished
#   episodes), no counterpart.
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
