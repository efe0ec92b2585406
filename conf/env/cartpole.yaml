# CartPole-v1 (gymnasium's numpy-vectorised CartPoleVectorEnv under our lean TorchRL env)
defaults:
  - override /network@_global_.network: mlp
  - override /head@_global_.head: categorical
name: cartpole
backend: gym              # gym (our lean TorchRL env) | gym_wrapper (TorchRL's GymWrapper)
vectorization: auto       # auto | vector_entry_point (gymnasium's numpy envs: CartPole) | sync (SyncVectorEnv)
id: CartPole-v1
action_space: discrete    # what the env's actions are: discrete | continuous
num_envs: 8
max_episode_steps: null   # null: the gymnasium default (500)
solved_reward: 475        # evaluation mean that counts as solved
