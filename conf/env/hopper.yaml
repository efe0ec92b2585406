# MuJoCo Hopper-v5
defaults:
  - override /head@_global_.head: gaussian
name: hopper
backend: gym              # gym (our lean TorchRL env) | gym_wrapper (TorchRL's GymWrapper)
vectorization: auto       # auto | vector_entry_point (gymnasium's numpy envs: CartPole) | sync (SyncVectorEnv)
id: Hopper-v5
action_space: continuous
num_envs: 1
max_episode_steps: null
normalize_observations: false   # running mean/std of observations (frozen in evaluation), clipped at +-10
normalize_rewards: false        # rewards divided by the running std of the discounted return
reward_norm_gamma: 0.99         # that return's discount (set it to algo.gamma)
solved_reward: null
