# ALE Pong from pixels, Karpathy's preprocessing: 80x80 binarised difference frames
defaults:
  - override /network@_global_.network: karpathy
  - override /head@_global_.head: bernoulli
  - override /optim@_global_.optim: rmsprop
name: pong
backend: pong
id: ALE/Pong-v5
action_space: discrete
num_envs: 32                      # more envs amortise TorchRL's per-step overhead
frameskip: 4
repeat_action_probability: 0.25   # ALE v5 sticky actions
action_subset: [3, 2]             # action index -> ALE action: 0 -> DOWN (3), 1 -> UP (2)
solved_reward: null
