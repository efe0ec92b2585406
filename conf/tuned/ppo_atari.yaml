# @package _global_
# CleanRL's ppo_atari on the standard Atari setup (env=atari: 84x84x4, frame skip 4, noop 30,
# episodic life, sticky actions 0.25 as ALE v5; rewards clipped in the loss only): Nature CNN
# with one trunk for policy and value, 8 envs x 128 steps, 4 epochs of 4 minibatches, Adam
# lr 2.5e-4 (eps 1e-5) annealed to 0, gamma 0.99, GAE lambda 0.95, clip 0.1 (CleanRL anneals
# nothing but the lr), value clipping 0.1, entropy 0.01, value 0.5, grad norm 0.5. CleanRL
# reaches ~20 on Pong within 10M agent steps; budget here 10M frames = 2.5M agent steps.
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
algo:
  gamma: 0.99
  lmbda: 0.95
  clip_epsilon: 0.1
  clip_value: 0.1
  normalize_advantage: true
  entropy_coeff: 0.01
  critic_coeff: 0.5
  epochs: 4
  minibatch_size: 256
collector:
  steps_per_env: 128
env:
  num_envs: 8
total_frames: 2500000      # agent steps (10M emulator frames)
eval:
  interval_frames: 100000
  episodes: 10
  max_steps: 27000         # 108k emulator frames: a whole game
  stop_when_solved: true
checkpoint:
  interval_frames: 100000
