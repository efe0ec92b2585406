# The standard Atari setup of env=atari (its keys; tuned/{a2c,ppo}_pong.yaml put Pong in it too)
backend: atari
game: Pong
action_space: discrete            # Categorical over the game's minimal action set
num_envs: 8
frameskip: 4                      # agent step = 4 emulator frames, the action repeated
repeat_action_probability: 0.25   # ALE v5 sticky actions (per emulator frame)
noop_max: 30                      # a reset plays a random number (at most 30) of no-op frames
stack: 4                          # observation uint8 [stack, height, width]
height: 84
width: 84
grayscale: true
maxpool: true                     # each frame: pixel max of the last two emulator frames of the step
episodic_life: true               # training env only: terminated at a lost life, game_over at the end of the game
fire_reset: true                  # FIRE after a reset, in games whose action set has FIRE (the native use_fire_reset)
max_episode_frames: 108000        # truncation, in emulator frames (30 minutes of play)
num_threads: 0                    # native env threads; 0: one per usable core, at most num_envs
reward_clipping: true             # the trainer's losses see sign(reward); the env, logs and evaluation: raw game score
solved_reward: null
