# Every hyperparameter of a run lives in this tree; `python train.py --cfg job` prints it
# composed, and each run folder keeps it in .hydra/config.yaml.
defaults:
  - _self_
  - algo: reinforce
  - network: mlp
  - head: categorical
  - optim: adam
  # the env comes after network/head/optim: its defaults pick the ones that suit it
  - env: cartpole
  # algorithm x env tuning (conf/tuned/<algo>_<env>.yaml), when there is one
  - optional tuned: ${algo}_${env}

seed: 0
device: auto              # auto: CUDA when present, else CPU; or cpu, cuda, cuda:1 ...
threads: 1                # torch CPU threads; 0: torch's default. The envs' own threads come on top
total_frames: 300000      # budget in env frames (agent steps, all envs together)
resume: null              # a run folder (or its checkpoint.pt) to continue

collector:
  episodes_per_batch: 20  # whole episodes per gradient step (Karpathy: 10)
  frames_per_batch: 512   # how many env steps the collector takes between checks

eval:
  interval_frames: 5000   # deterministic evaluation every this many frames (0: only at the end)
  episodes: 10            # evaluation episodes, run as parallel envs
  max_steps: 1000         # step cap of an evaluation episode
  stop_when_solved: true  # stop once the evaluation reaches env.solved_reward

checkpoint:
  interval_frames: 50000  # atomic <run folder>/checkpoint.pt every this many frames (0: only at the end)

logger:
  progress_bar: true

hydra:
  job:
    chdir: false
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${hydra:runtime.choices.algo}_${hydra:runtime.choices.env}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
