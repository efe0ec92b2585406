# Batches from TorchRL's Collector in the training process (pg_modules/app/trainers/collectors.py);
# each algo sets its mode. The default, and the fastest on one machine for every env here.
kind: single
mode: episodes          # episodes: whole episodes per update (REINFORCE) | steps: steps_per_env steps of every env (A2C, PPO)
episodes_per_batch: 20  # mode=episodes: whole episodes per update (Karpathy: 10)
frames_per_batch: 512   # mode=episodes: env steps the collector takes between checks
steps_per_env: 5        # mode=steps: a batch is env.num_envs x steps_per_env frames
threads: auto           # torch threads while collecting: auto = 1 for env=pong (the ALE's threads step it; kind=single, CPU), else the run's threads; N
