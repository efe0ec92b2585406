# Any ALE game, standard Atari setup (Machado et al. 2018 / ALE v5 + DQN preprocessing), all of it in
# the C++ code of ale_py's native vector env (pg_modules.envs.ale.AleVectorEnv), no Python transforms.
#   python train.py env=atari env.game=Breakout
# game: CamelCase ALE name (Pong, Breakout, MontezumaRevenge, ALE/Breakout-v5) or ROM id
# (montezuma_revenge); the ROM ids: python -c "import ale_py.roms; print(ale_py.roms.get_all_rom_ids())"
defaults:
  - atari/standard@_here_        # the setup itself (conf/env/atari/standard.yaml), shared with tuned/{a2c,ppo}_pong.yaml
  - _self_
  - override /network@_global_.network: nature_cnn
  - override /head@_global_.head: categorical
name: atari
