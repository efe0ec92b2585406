# MuJoCo Hopper-v5
defaults:
  - override /head@_global_.head: gaussian
name: hopper
backend: gym
id: Hopper-v5
action_space: continuous
num_envs: 1
max_episode_steps: null
solved_reward: null
