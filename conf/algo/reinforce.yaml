# @package _global_
# REINFORCE (Monte-Carlo policy gradient), pg_modules.objectives.ReinforceLoss
algo:
  name: reinforce
  gamma: 0.99               # discount, in [0, 1]
  return_type: reward_to_go # total (G of the whole episode) | reward_to_go (G_t, causality)
  reset_on_reward: false    # restart the return at every non-zero reward (Pong points)
  baseline: value           # none | batch_mean | running_mean | value (learned V(s))
  running_mean_decay: 0.9   # for baseline=running_mean, in [0, 1)
  standardize: true         # standardize the advantage over the batch
  entropy_coeff: 0.0        # entropy bonus weight, >= 0
  critic_coeff: 1.0         # weight of the V(s) regression loss (baseline=value), >= 0
  loss_critic_type: l2      # l2 | l1 | smooth_l1
  separate_losses: false    # with network.shared_trunk (and baseline=value): keep the critic loss's gradient out of the trunk
collector:
  mode: episodes            # REINFORCE needs whole episodes
