# @package _global_
# Q actor-critic: critic Q(s, a) trained with the SARSA TD error r + gamma Q(s', a') - Q(s, a),
# actor weighted by Q(s, a). pg_modules.objectives.QActorCriticLoss
algo:
  name: qac
  gamma: 0.99
  entropy_coeff: 0.0
  critic_coeff: 0.5
  loss_critic_type: l2      # l2 | l1 | smooth_l1
  separate_losses: false    # with network.shared_trunk: keep the critic loss's gradient out of the trunk
collector:
  mode: steps
  steps_per_env: 8          # env.num_envs x 8 frames per update; a' is the next stored action
optim:
  lr: 0.001
