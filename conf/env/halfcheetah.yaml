defaults:
  - override /head@_global_.head: gaussian
name: halfcheetah
backend: gym
id: HalfCheetah-v5
action_space: continuous
num_envs: 4
max_episode_steps: null
solved_reward: null
