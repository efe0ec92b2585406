# MuJoCo InvertedPendulum-v5 (1-D force, episodes of at most 1000 steps)
defaults:
  - override /head@_global_.head: gaussian
name: inverted_pendulum
backend: gym
id: InvertedPendulum-v5
action_space: continuous
num_envs: 8
max_episode_steps: null
solved_reward: 1000
