# @package _global_
# CleanRL's ppo_atari.py (Args, field for field; tests/app/test_recipes.py checks each against a
# table of CleanRL's values): Nature CNN with one trunk for policy and value (orthogonal init,
# policy gain 0.01, value gain 1), 8 envs x 128 steps, 4 epochs of 4 minibatches (256), Adam
# lr 2.5e-4 (eps 1e-5) annealed to 0 over CleanRL's 9765 iterations of 1024 (10M agent steps), gamma 0.99, GAE lambda 0.95,
# advantages normalised per minibatch, clip 0.1, value clipping 0.1 (CleanRL's clip_vloss uses
# clip_coef), entropy 0.01, value 0.5 x CleanRL's 0.5 x MSE = critic_coeff 0.25 with l2, grad norm
# 0.5. Env as CleanRL's *NoFrameskip-v4 + wrappers: no sticky actions, noop 30, frame skip 4 with
# the max of the last two frames, episodic life, fire reset, rewards clipped (in the loss here:
# logs and evaluation see the raw score), 84x84 grey, 4 frames stacked, 108k-frame limit.
# Deliberate differences:
# - total_frames: 2.5M agent steps (10M emulator frames), CleanRL runs 10M agent steps; the lr
#   schedule is CleanRL's all the same (optim.anneal_frames), so every update's lr is CleanRL's;
# - the ALE's native vector env greys then resizes; CleanRL resizes RGB then greys (cv2);
# - a truncated episode (108k frames) is bootstrapped; CleanRL's `dones` treats it as terminal;
# - evaluation: 10 episodes every 100k agent steps, deterministic (CleanRL reports training
#   episodes); eval.stop_when_solved stops the run at the env's solved_reward.
# CleanRL's Pong: 20.36 +- 0.20 after 10M agent steps.
network:
  name: nature_cnn
  hidden: 512
  shared_trunk: true
head:
  name: categorical
optim:
  name: adam
  lr: 0.00025
  eps: 1.0e-05
  max_grad_norm: 0.5
  anneal_lr: true
  anneal_frames: 9999360   # CleanRL's schedule: num_iterations = 10M // 1024 = 9765 batches of 1024
algo:
  gamma: 0.99
  estimator: gae
  lmbda: 0.95
  clip_epsilon: 0.1
  clip_value: 0.1
  normalize_advantage: true
  entropy_coeff: 0.01
  critic_coeff: 0.25
  loss_critic_type: l2
  epochs: 4
  minibatch_size: 256
collector:
  steps_per_env: 128
env:
  num_envs: 8
  repeat_action_probability: 0.0   # *NoFrameskip-v4: no sticky actions (ALE v5's 0.25 otherwise)
total_frames: 2500000      # agent steps (10M emulator frames)
eval:
  interval_frames: 100000
  episodes: 10
  max_steps: 27000         # 108k emulator frames: a whole game
  stop_when_solved: true
checkpoint:
  interval_frames: 100000
