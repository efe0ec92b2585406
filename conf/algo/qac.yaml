# @package _global_
# Q actor-critic: critic Q(s, a) trained with the SARSA TD error r + gamma Q(s', a') - Q(s, a),
# actor weighted by Q(s, a). pg_modules.objectives.QActorCriticLoss
defaults:
  - override /optim: sgd      # the lecture's plain gradient steps: Adam's normalisation lets the
                              # Q-weighted actor drift to one action (measured on CartPole)
algo:
  name: qac
  gamma: 0.9                # Q's scale is about 1 / (1 - gamma), and with it the actor's step: 0.99 learned
                            # 3-4x slower on CartPole
  entropy_coeff: 0.0
  critic_coeff: 10.0        # the critic's step size relative to the actor's (the lecture's alpha_2 / alpha_1)
  loss_critic_type: l2      # l2 | l1 | smooth_l1
  separate_losses: false    # with network.shared_trunk: keep the critic loss's gradient out of the trunk
collector:
  mode: steps
  steps_per_env: 8          # env.num_envs x 8 frames per update; a' is the next stored action
optim:
  lr: 0.02
  max_grad_norm: 10.0
