# Every hyperparameter of a run lives in this tree; `python train.py --cfg job` prints it
# composed, and each run folder keeps it in .hydra/config.yaml.
defaults:
  - _self_
  - network: mlp
  - head: categorical
  - optim: adam
  - collector: single     # which TorchRL collector: single | multi_sync | multi_async | ray (conf/collector/)
  - logger: csv             # csv | tensorboard | wandb (conf/logger/): CSV always, TensorBoard / offline wandb beside it
  # algo and env come after network/head/optim: their defaults pick the ones that suit them
  # (where both pick an optimizer, the env's wins: env=pong's RMSprop)
  - algo: reinforce
  - env: cartpole
  # algorithm x env tuning (conf/tuned/<algo>_<env>.yaml), when there is one
  - optional tuned: ${algo}_${env}

seed: 0
device: auto              # auto: CUDA when present, else CPU; or cpu, cuda, cuda:1 ...
threads: auto             # torch CPU threads: auto (1, or one per usable core where that trains the network >= 1.25x faster; measured, cached for an hour; docs/guide.md), N, or 0 (torch's default). The envs' own threads come on top
precision: auto           # networks' compute dtype: auto (bfloat16 autocast where it times >= 1.1x faster for this network on this machine, else float32; docs/guide.md) | float32 | bfloat16
total_frames: 300000      # budget in env frames (agent steps, all envs together)
resume: null              # a run folder (or its checkpoint.pt) to continue

eval:
  interval_frames: 5000   # deterministic evaluation every this many frames (0: only at the end)
  episodes: 10            # evaluation episodes, run as parallel envs
  max_steps: 1000         # step cap of an evaluation episode
  stop_when_solved: true  # stop once the evaluation reaches env.solved_reward
  video: false            # true: each evaluation also records video_episodes deterministic episodes on one rendering env to
                          # <run>/videos/eval_<frames>.mp4 (each capped at max_steps; MuJoCo/classic control: gymnasium's
                          # rgb_array render, Pong/Atari: the ALE's RGB screen). Needs: pip install imageio imageio-ffmpeg
  video_episodes: 1       # episodes in each video

checkpoint:
  interval_frames: 50000  # atomic <run folder>/checkpoint.pt every this many frames (0: only at the end)
  keep: 3                 # checkpoints kept: checkpoint.pt (the newest) is a link to checkpoint-<frames>.pt, the
                          # keep newest of which stay (1: checkpoint.pt alone). The replay buffer is kept once

logger:                   # + name (and wandb's project, mode) from the logger group above
  progress_bar: true
  interval_frames: 1000  # a training CSV row (means since the last one) every this many frames (0: every batch)

hydra:
  job:
    chdir: false
  callbacks:
    sweep_summary:          # <sweep dir>/sweep_summary.csv: a row per finished job; exit 1 if any failed
      _target_: pg_modules.app.sweeps.SweepSummary
  run:                      # resume=<run folder or its checkpoint>: that folder (the run goes on in it), else a new one
    dir: ${resume_dir:${resume},outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${hydra:runtime.choices.algo}_${hydra:runtime.choices.env}}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${job_dirname:${hydra.job.num},${hydra.job.override_dirname}}  # <n>_<overrides>, cut to fit a file name
