# Every hyperparameter of a run lives in this tree; `python train.py --cfg job` prints it
# composed, and each run folder keeps it in .hydra/config.yaml.
defaults:
  - _self_
  - network: mlp
  - head: categorical
  - optim: adam
  # algo and env come after network/head/optim: their defaults pick the ones that suit them
  # (where both pick an optimizer, the env's wins: env=pong's RMSprop)
  - algo: reinforce
  - env: cartpole
  # algorithm x env tuning (conf/tuned/<algo>_<env>.yaml), when there is one
  - optional tuned: ${algo}_${env}

seed: 0
device: auto              # auto: CUDA when present, else CPU; or cpu, cuda, cuda:1 ...
threads: 1                # torch CPU threads; 0: torch's default. The envs' own threads come on top
precision: auto           # networks' compute dtype: auto (bfloat16 autocast of image networks on AMX CPUs or bf16 GPUs, else float32) | float32 | bfloat16
total_frames: 300000      # budget in env frames (agent steps, all envs together)
resume: null              # a run folder (or its checkpoint.pt) to continue

collector:                # batches from TorchRL's Collector; each algo sets its mode
  mode: episodes          # episodes: whole episodes per update (REINFORCE) | steps: steps_per_env steps of every env (A2C, PPO)
  episodes_per_batch: 20  # mode=episodes: whole episodes per update (Karpathy: 10)
  frames_per_batch: 512   # mode=episodes: env steps the collector takes between checks
  steps_per_env: 5        # mode=steps: a batch is env.num_envs x steps_per_env frames

eval:
  interval_frames: 5000   # deterministic evaluation every this many frames (0: only at the end)
  episodes: 10            # evaluation episodes, run as parallel envs
  max_steps: 1000         # step cap of an evaluation episode
  stop_when_solved: true  # stop once the evaluation reaches env.solved_reward

checkpoint:
  interval_frames: 50000  # atomic <run folder>/checkpoint.pt every this many frames (0: only at the end)

logger:
  progress_bar: true
  interval_frames: 1000  # a training CSV row (means since the last one) every this many frames (0: every batch)

hydra:
  job:
    chdir: false
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${hydra:runtime.choices.algo}_${hydra:runtime.choices.env}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
