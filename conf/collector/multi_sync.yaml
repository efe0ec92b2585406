# TorchRL's MultiSyncCollector: `workers` processes, each with its own env.num_envs envs and a
# copy of the policy (new weights after every update); a batch is one rollout of every worker,
# the envs side by side (mode=steps: workers x env.num_envs x steps_per_env frames)
defaults:
  - single
  - _self_
kind: multi_sync
workers: 2
