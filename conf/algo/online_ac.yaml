# @package _global_
# Online actor-critic (the lecture notes' algorithm): one update after every environment
# step (batched over the envs), advantage and critic target from TD(0):
# A = r + gamma V(s') - V(s). pg_modules.objectives.A2CLoss with the TD0 estimator.
algo:
  name: online_ac
  gamma: 0.99
  estimator: td0            # td0 | td1 | td_lambda | gae | nstep | mc (the seeds' online algorithm: td0)
  lmbda: 1.0
  nstep: 1
  critic_target: td         # td | mc
  entropy_coeff: 0.0
  critic_coeff: 0.5
  loss_critic_type: l2      # l2 | l1 | smooth_l1
  separate_losses: false    # with network.shared_trunk: keep the critic loss's gradient out of the trunk
collector:
  mode: steps
  steps_per_env: 1          # one update per env step
optim:
  lr: 0.001
