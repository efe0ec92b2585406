# @package _global_
# PPO with the clipped surrogate, pg_modules.objectives.ClipPPOLoss: the batch's advantage is
# computed once, then `epochs` passes over minibatches drawn without replacement.
algo:
  name: ppo
  gamma: 0.99
  estimator: gae            # td0 | td1 | td_lambda | gae | nstep | mc
  lmbda: 0.95
  nstep: 5
  critic_target: td         # td | mc
  clip_epsilon: 0.2         # surrogate clip range, in (0, 1)
  clip_value: null          # clip the critic's update to +-clip_value around the old values; null: off
  normalize_advantage: true # per minibatch
  entropy_coeff: 0.0
  critic_coeff: 0.5
  loss_critic_type: l2      # l2 | l1 | smooth_l1
  separate_losses: false    # with network.shared_trunk: keep the critic loss's gradient out of the trunk
  epochs: 10                # passes over each batch
  minibatch_size: 64        # frames per gradient step (TorchRL's SamplerWithoutReplacement)
collector:
  mode: steps
  steps_per_env: 256        # env.num_envs x 256 frames per batch
optim:
  lr: 0.0003
  max_grad_norm: 0.5
