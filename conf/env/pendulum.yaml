defaults:
  - override /head@_global_.head: gaussian
name: pendulum
backend: gym
id: Pendulum-v1
action_space: continuous
num_envs: 8
max_episode_steps: null
solved_reward: null
