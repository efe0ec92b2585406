# the CSV logs plus TorchRL's WandbLogger in <run>/wandb/: one history row per CSV row, train/step and
# eval/step = env frames, the composed config as the run's config. Needs: pip install wandb
name: wandb
project: pg_modules   # wandb project name
mode: offline         # offline: no account, no network (upload later: wandb sync <run>/wandb/offline-run-*) | online (needs wandb login)
