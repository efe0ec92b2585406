# @package _global_
# Batched advantage actor-critic (A2C): n-step batches from many envs, one update each,
# pg_modules.objectives.A2CLoss. Defaults are Stable-Baselines3's A2C.
defaults:
  - override /optim: rmsprop    # SB3's A2C optimizer
algo:
  name: a2c
  gamma: 0.99               # discount, in [0, 1]
  estimator: gae            # advantage: td0 | td1 | td_lambda | gae | nstep | mc
  lmbda: 1.0                # GAE / TD(lambda) lambda, in [0, 1] (1: n-step Monte-Carlo within the batch)
  nstep: 5                  # estimator=nstep: steps before bootstrapping
  critic_target: td         # the critic's target: td (the estimator's bootstrapped return) | mc (Monte-Carlo return)
  entropy_coeff: 0.0        # entropy bonus weight, >= 0
  critic_coeff: 0.5         # weight of the critic loss, >= 0
  loss_critic_type: l2      # l2 | l1 | smooth_l1
  separate_losses: false    # with network.shared_trunk: keep the critic loss's gradient out of the trunk
collector:
  mode: steps
  steps_per_env: 5          # n-step batches: env.num_envs x 5 frames per update
optim:                      # RMSprop (alpha 0.99, eps 1e-5), as SB3's A2C
  lr: 0.0007
  max_grad_norm: 0.5
