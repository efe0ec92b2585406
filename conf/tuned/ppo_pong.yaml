# @package _global_
# algo=ppo env=pong: Pong in the standard Atari setup (env=atari's, not Karpathy's 80x80
# difference frames, which stay REINFORCE's) with CleanRL's ppo_atari (tuned/ppo_atari.yaml)
defaults:
  - /env/atari/standard@env
  - ppo_atari
  - _self_
env:
  name: pong
  solved_reward: 18       # the issue's bar: a 10-episode evaluation of +18 stops the run (eval.stop_when_solved)
  action_subset: null     # env=pong's Karpathy action subset: not used by the standard setup (all of Pong's actions)
optim:
  alpha: null             # env=pong's RMSprop decay: not used by Adam
